"""Data layer: BRDF tables, parameterizations, interpolation, HDF5 store, codecs, formats.

Note: PyTables also installs a top-level package called ``tables``.  This project's
``tables`` is installed into its own virtual environment (see README); importing
``tables`` there gives this package, which a test checks via :data:`IS_GONIO_TABLES`.
`tables` may import `sim`, nothing else of this project.
"""

from tables.errors import ExportError, FormatError, GridError, StoreError, TableError
from tables.param import Axis, Parameterization, halfdiff3, halfdiff3u, halfdiff4, layout_for, spherical4
from tables.table import Table, directional_albedo, hemisphere_image
from tables.samples import ScatteredSamples
from tables.h5tables import FILTERS, TableFile, open, read_table, save
from tables.store import CampaignReader, CampaignStore, new_batch, reading_dtype
from tables.gridding import grid, samples_from_readings
from tables.formats.merl import read_merl, write_merl
from tables.formats.rgl import RGLMaterial, read_rgl
from tables.warped import WarpedTable, WarpGrid
from tables.formats.astm import read_astm

#: Marker that this is the gonio project's `tables` package, not PyTables.
IS_GONIO_TABLES = True

__all__ = [
    "IS_GONIO_TABLES", "TableError", "GridError", "FormatError", "StoreError", "ExportError",
    "Axis", "Parameterization", "spherical4", "halfdiff3", "halfdiff3u", "halfdiff4", "layout_for",
    "Table", "directional_albedo", "hemisphere_image", "ScatteredSamples",
    "FILTERS", "TableFile", "open", "read_table", "save",
    "CampaignStore", "CampaignReader", "new_batch", "reading_dtype", "grid", "samples_from_readings",
    "read_merl", "write_merl", "RGLMaterial", "read_rgl", "read_astm",
    "WarpedTable", "WarpGrid",
]
