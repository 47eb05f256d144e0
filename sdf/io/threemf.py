"""The 3D Manufacturing Format (3MF): a zip package holding one mesh object in millimetres.

The package has the three parts every 3MF reader expects (``[Content_Types].xml``,
``_rels/.rels`` and ``3D/3dmodel.model``). A mesh with colours carries them as the materials
extension's ``colorgroup``: one ``<m:color>`` per distinct 8-bit sRGB colour, and each triangle
names the colour of each of its corners (``pid``, ``p1``, ``p2``, ``p3``), which slicers read as
per-vertex colour. The scene's units are taken as millimetres (SPEC §6.3).

The XML is written with the same %-formatting of whole arrays as the text formats of
``sdf.io.export`` (a DOM or ElementTree of a million elements is ten times slower and no safer:
every value is a number or a fixed name).

>>> import zipfile, io
>>> from sdf.mesh.indexed import Mesh
>>> v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
>>> f = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
>>> package = zipfile.ZipFile(io.BytesIO(export_3mf(Mesh(v, f, v, colors=v))))
>>> sorted(package.namelist())
['3D/3dmodel.model', '[Content_Types].xml', '_rels/.rels']
>>> model = package.read("3D/3dmodel.model").decode()
>>> model.count("<m:color "), model.count("<triangle "), 'unit="millimeter"' in model
(4, 4, True)
"""

from __future__ import annotations

import io
import zipfile

import numpy as np

from sdf.mesh.indexed import Mesh

MEDIA_TYPE = "model/3mf"
CORE = "http://schemas.microsoft.com/3dmanufacturing/core/2015/02"
MATERIALS = "http://schemas.microsoft.com/3dmanufacturing/material/2015/02"

CONTENT_TYPES = """<?xml version="1.0" encoding="UTF-8"?>
<Types xmlns="http://schemas.openxmlformats.org/package/2006/content-types">
 <Default Extension="rels" ContentType="application/vnd.openxmlformats-package.relationships+xml"/>
 <Default Extension="model" ContentType="application/vnd.ms-package.3dmanufacturing-3dmodel+xml"/>
</Types>
"""
RELATIONSHIPS = """<?xml version="1.0" encoding="UTF-8"?>
<Relationships xmlns="http://schemas.openxmlformats.org/package/2006/relationships">
 <Relationship Target="/3D/3dmodel.model" Id="rel0"
  Type="http://schemas.microsoft.com/3dmanufacturing/2013/01/3dmodel"/>
</Relationships>
"""


def _model(mesh: Mesh, generator: str) -> str:
    """The 3dmodel.model XML of one object (with its colour group when the mesh has colours)."""
    nv, nf = len(mesh.vertices), len(mesh.faces)
    if nf == 0:  # a 3MF mesh object needs triangles: an empty build
        return (f'<?xml version="1.0" encoding="UTF-8"?>\n<model unit="millimeter" xml:lang="en-US" '
                f'xmlns="{CORE}">\n<resources/>\n<build/>\n</model>\n')
    vertices = '<vertex x="%.9g" y="%.9g" z="%.9g"/>\n' * nv % tuple(mesh.vertices.ravel().tolist())
    resources, object_colour = "", ""
    if mesh.colors is None:
        triangles = '<triangle v1="%d" v2="%d" v3="%d"/>\n' * nf % tuple(mesh.faces.ravel().tolist())
    else:
        rgb = np.rint(np.clip(mesh.colors, 0.0, 1.0) * 255.0).astype(np.int64)
        palette, index = np.unique(rgb[:, 0] << 16 | rgb[:, 1] << 8 | rgb[:, 2], return_inverse=True)
        colours = "".join(f'<m:color color="#{c:06X}"/>\n' for c in palette.tolist())
        resources = f'<m:colorgroup id="1">\n{colours}</m:colorgroup>\n'
        object_colour = ' pid="1" pindex="0"'
        corners = np.hstack([mesh.faces, index.reshape(-1)[mesh.faces]])
        triangles = ('<triangle v1="%d" v2="%d" v3="%d" pid="1" p1="%d" p2="%d" p3="%d"/>\n' * nf
                     % tuple(corners.ravel().tolist()))
    return (f'<?xml version="1.0" encoding="UTF-8"?>\n'
            f'<model unit="millimeter" xml:lang="en-US" xmlns="{CORE}" xmlns:m="{MATERIALS}">\n'
            f'<metadata name="Application">{generator}</metadata>\n<resources>\n{resources}'
            f'<object id="2" type="model"{object_colour}>\n<mesh>\n<vertices>\n{vertices}</vertices>\n'
            f'<triangles>\n{triangles}</triangles>\n</mesh>\n</object>\n</resources>\n'
            f'<build>\n<item objectid="2"/>\n</build>\n</model>\n')


def export_3mf(mesh: Mesh, generator: str = "sdf-service") -> bytes:
    """The mesh as a 3MF package (deflated), colours as a ``colorgroup`` when it has them."""
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED, compresslevel=1) as package:
        package.writestr("[Content_Types].xml", CONTENT_TYPES)
        package.writestr("_rels/.rels", RELATIONSHIPS)
        package.writestr("3D/3dmodel.model", _model(mesh, generator))
    return out.getvalue()
