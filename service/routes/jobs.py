"""Jobs: ``POST /v1/jobs`` (202 + Location), ``GET /v1/jobs/{id}``, ``GET /v1/jobs/{id}/result``,
``DELETE /v1/jobs/{id}`` (cancel a queued or running job: 202; remove an ended one: 204)."""

from __future__ import annotations

import logging
import re

from fastapi import APIRouter, Depends, Request
from fastapi.responses import JSONResponse, Response

import sdf
from service.deps import Services, ServicesDep, errors, negotiate, problem, request_body, require_api_key
from service.encoding import gzipped
from service.models import JobCreated, JobStatus, MeshRequest
from service.problems import Problem
from service.routes.mesh import MESH_RESPONSES, file_response, read_plan
from service.work import Timings

router = APIRouter(prefix="/v1/jobs", tags=["jobs"], dependencies=[Depends(require_api_key)])
log = logging.getLogger("service.jobs")
_ID = re.compile(r"[0-9a-f]{32}")
PUBLIC = ("id", "status", "progress", "format", "created_at", "started_at", "finished_at", "expires_at",
          "vertices", "triangles", "error")


def _unavailable(exc: Exception) -> Problem:
    log.warning("job store failed: %s", exc)
    return Problem(503, "the job store does not answer; retry shortly", "store-unavailable",
                   headers={"Retry-After": "2"})


async def _job(svc: Services, job_id: str) -> dict:
    if not _ID.fullmatch(job_id):
        raise Problem(404, f"there is no job {job_id!r}: job ids are 32 hex digits", "job-not-found")
    try:
        job = await svc.jobs.get(job_id)
    except Exception as exc:  # noqa: BLE001 - Redis gone
        raise _unavailable(exc) from None
    if job is None:
        raise Problem(404, f"there is no job {job_id}: it never existed, or it finished more than "
                      "SDF_JOB_TTL_S seconds ago and expired", "job-not-found")
    return job


def _status(job: dict) -> dict:
    out = {key: job.get(key) for key in PUBLIC}
    out["result"] = f"/v1/jobs/{job['id']}/result" if job["status"] == "done" else None
    return out


@router.post("", operation_id="create_job", summary="Start a mesh job", status_code=202,
             response_model=None, openapi_extra=request_body(MeshRequest),
             responses={202: {"model": JobCreated, "headers": {"Location": {"schema": {"type": "string"}}}},
                        **errors(400, 401, 413, 415, 422, 503)})
async def create_job(request: Request, svc: ServicesDep):
    """Accepts the body of `POST /v1/mesh` and answers at once; poll the `Location`."""
    plan = await read_plan(request, svc.settings, Timings(), svc.assets, svc.plans)
    try:
        job = await svc.jobs.submit(plan, sdf.MEDIA_TYPES[plan.format])
    except Problem:
        raise
    except Exception as exc:  # noqa: BLE001
        raise _unavailable(exc) from None
    location = f"/v1/jobs/{job['id']}"
    return JSONResponse({"id": job["id"], "status": job["status"], "location": location}, status_code=202,
                        headers={"Location": location})


@router.get("/{job_id}", operation_id="get_job", summary="A job's status and progress",
            response_model=None, responses={200: {"model": JobStatus}, **errors(401)} | {
                404: problem("no such job (or it expired)")})
async def get_job(svc: ServicesDep, job_id: str):
    """`status` is queued, running, done or failed; `progress` goes from 0 to 1; a failed job's
    `error` says why, as a problem."""
    return JSONResponse(_status(await _job(svc, job_id)))


@router.get("/{job_id}/result", operation_id="get_job_result", summary="A finished job's mesh file",
            response_class=Response, responses={
                **{k: v for k, v in MESH_RESPONSES.items() if k in (200, 401, 503)},
                404: problem("no such job, or it or its result expired"),
                409: problem("the job is not done (still queued or running, or failed: see its error)")})
async def get_job_result(request: Request, svc: ServicesDep, job_id: str):
    """The file, with the same headers as `POST /v1/mesh` gives."""
    job = await _job(svc, job_id)
    if job["status"] != "done":
        why = job["error"]["detail"] if job["status"] == "failed" and job.get("error") else None
        detail = (f"job {job_id} failed: {why}" if why else
                  f"job {job_id} was cancelled: it has no result" if job["status"] == "cancelled" else
                  f"job {job_id} is {job['status']} ({job['progress']:.0%}); poll /v1/jobs/{job_id}")
        raise Problem(409, detail, "job-not-done", status_of_job=job["status"])
    try:
        entry = await svc.jobs.result(job_id)
    except Exception as exc:  # noqa: BLE001
        raise _unavailable(exc) from None
    if entry is None:
        raise Problem(404, f"the result of job {job_id} has expired", "job-not-found")
    timings = Timings()
    for stage, seconds in job.get("timings", {}).items():
        timings.add(stage, seconds)
    return await gzipped(request.headers.get("accept-encoding"),
                         negotiate(request, file_response(entry, job["key"], timings, "job")))


@router.delete("/{job_id}", operation_id="delete_job", summary="Cancel a job, or remove an ended one",
               status_code=202, response_model=None, responses={
                   202: {"model": JobStatus, "description": "the job was queued or running: it is cancelled "
                         "(its worker is stopped within a second) and its result answers 409"},
                   204: {"description": "the job had ended: it and its result are removed"},
                   **errors(401, 503), 404: problem("no such job (or it expired)")})
async def delete_job(svc: ServicesDep, job_id: str):
    """Cancels a queued or running job (202, with its status, now `cancelled`), on whichever replica
    runs it; deleting a job that has ended (done, failed or cancelled) removes it and its result (204)."""
    await _job(svc, job_id)  # 404 for an id that is not a job
    try:
        outcome = await svc.jobs.cancel(job_id)
        job = await svc.jobs.get(job_id) if outcome == "cancelled" else None
    except Exception as exc:  # noqa: BLE001 - Redis gone
        raise _unavailable(exc) from None
    if outcome is None:
        raise Problem(404, f"there is no job {job_id}", "job-not-found")
    if outcome == "removed":
        return Response(status_code=204)
    return JSONResponse(_status(job or {"id": job_id, "status": "cancelled"}), status_code=202,
                        headers={"Location": f"/v1/jobs/{job_id}"})
