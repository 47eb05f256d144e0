"""The README's pictures (openapi/images/*.png), drawn as ``POST /v1/render`` draws them: an example
scene meshed (``sdf.mesh_with``) and pictured offscreen (``sdf.io.render``). Scenes with sharp parts
(cut walls, caps on the bounds) are meshed with ``extractor="dual"``, so their edges stay sharp.

    python tests/readme_pictures.py              # every picture
    python tests/readme_pictures.py mug chain    # some of them
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CAMERA = {"width": 400, "height": 300, "azimuth": -35, "elevation": 25, "zoom": 1.1}
# name: the example it draws, what the request changes (bounds, a turn of the scene) and the camera.
PICTURES = {
    "mug": {"extractor": "dual"},
    "chain": {},
    "gyroid_tile": {"extractor": "dual", "camera": {"azimuth": 30}},
    "blobby_figure": {},
    "femur_infill": {"extractor": "dual", "turn": [0, -90, 0],  # lying along x,
                     "bounds": {"min": [-2.4, -0.65, -0.9], "max": [2.3, 0.65, 0.0]},  # cut open at z = 0
                     "camera": {"width": 480, "azimuth": -10, "elevation": 55, "zoom": 1.0}},
}


def picture(name: str) -> bytes:
    """The PNG of one entry of ``PICTURES``."""
    import sdf
    from sdf.io.render import render
    from sdf.mesh import MeshSettings, mesh_with

    spec = PICTURES[name]
    request = json.loads((ROOT / "openapi" / "examples" / f"{name}.json").read_text())
    scene = request["scene"]
    if "turn" in spec:
        scene = {"type": "transform", "rotate": {"euler": spec["turn"]}, "child": scene}
    settings = MeshSettings(resolution=spec.get("resolution", 160), bounds=spec.get("bounds", request.get("bounds")),
                            extractor=spec.get("extractor", "marching_cubes"))
    return render(mesh_with(sdf.load(scene), settings), **{**CAMERA, **spec.get("camera", {})})


def main(names: list[str]) -> None:
    for name in names or list(PICTURES):
        path = ROOT / "openapi" / "images" / f"{name}.png"
        path.write_bytes(picture(name))
        print(path.relative_to(ROOT))


if __name__ == "__main__":
    main(sys.argv[1:])
