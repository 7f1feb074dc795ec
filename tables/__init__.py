"""Data layer: BRDF tables, parameterizations, interpolation, HDF5 store, codecs, formats.

Note: PyTables also installs a top-level package called ``tables``.  This project's
``tables`` is installed into its own virtual environment (see README); importing
``tables`` there gives this package, which a test checks via :data:`IS_GONIO_TABLES`.
`tables` may import `sim`, nothing else of this project.
"""

from tables.errors import TableError

#: Marker that this is the gonio project's `tables` package, not PyTables.
IS_GONIO_TABLES = True

__all__ = ["TableError", "IS_GONIO_TABLES"]
