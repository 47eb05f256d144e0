"""One APIRouter per module; ``ROUTERS`` is the order the app includes them in."""

from service.routes import assets, docs, evaluate, health, jobs, mesh, nodes, playground, render, validate, verify

ROUTERS = [mesh.router, render.router, evaluate.router, validate.router, verify.router, nodes.router, jobs.router,
           assets.router, health.router, docs.router, playground.router]
