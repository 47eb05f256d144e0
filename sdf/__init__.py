"""sdf: implicit modeling with signed distance fields, and their polygonization.

>>> import sdf
>>> node = sdf.load({"type": "sphere", "radius": 1})
>>> float(node([[0.0, 0.0, 0.0]])[0])
-1.0
"""

from sdf.errors import SceneError
from sdf.evaluate import evaluate
from sdf.scene import load, validate
from sdf.bounds import bounds
from sdf.nodes import Node

__all__ = ["Node", "SceneError", "bounds", "evaluate", "load", "validate"]
