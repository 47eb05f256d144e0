"""Output: mesh file writers (``export``) and offscreen pictures (``render``)."""

from sdf.io.export import EXPORTERS, MEDIA_TYPES, export

__all__ = ["EXPORTERS", "MEDIA_TYPES", "export"]
