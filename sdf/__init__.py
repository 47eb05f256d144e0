"""sdf: implicit modeling with signed distance fields, and their polygonization.

>>> import sdf
>>> node = sdf.load({"type": "sphere", "radius": 1})
>>> float(node([[0.0, 0.0, 0.0]])[0])
-1.0
"""

from sdf.errors import SceneError
from sdf.eval import bounds, evaluate, gradient
from sdf.eval.color import colors
from sdf.io import EXPORTERS, MEDIA_TYPES, export
from sdf.mesh import mesh
from sdf.mesh.indexed import Mesh
from sdf.nodes import Node
from sdf.scene import NODE_TYPES, load, validate

__all__ = [
    "EXPORTERS", "MEDIA_TYPES", "Mesh", "NODE_TYPES", "Node", "SceneError", "bounds", "colors",
    "evaluate", "export", "gradient", "load", "mesh", "validate",
]
