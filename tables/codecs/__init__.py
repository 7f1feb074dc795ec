"""Codecs: compressed, queryable forms of BRDF tables (one module per codec).

One interface: ``encode(table, codec, **params)`` returns an :class:`EncodedTable`, which
is a BRDF (``eval(wi, wo)``), reports its exact stored size (``nbytes``), stores itself in
HDF5 (``to_hdf5(group)``, read back with :func:`load`) and ``decode()``\\ s to a Table.
:func:`encode` times the encoding, including one pass through the HDF5 filters that
measures ``nbytes``, into ``encoded.encode_seconds`` (wall seconds).  ``decode()`` stores
float32 unless ``dtype=np.float64`` is asked for; the lossless codec keeps the precision of
the table it encoded (:mod:`tables.precision`).

=============  ==================================================  ===========================
codec          what is stored                                      claimed error
=============  ==================================================  ===========================
``lossless``   values (the table's float32/64), shuffle + gzip     none (bit-exact)
``quantized``  log-u16 / float16 / rounded-mantissa codes          ``error_bound()`` pointwise
``lowrank``    rank-r SVD factors of ln(f + ε)                     ``log_bound()`` RMS (nats)
``pca``        k coefficients on a shared Nielsen 2015 basis       none claimed (measured)
``fit``        GGX / Cook-Torrance / Lafortune parameters          none claimed (measured)
``factored``   1-D D, F, G, G' tables per lobe (Bagher et al. 2016)  residual by region (fit)
``residual``   factored base x int8 log-ratio table (coarse grid)  none claimed (measured)
=============  ==================================================  ===========================

``warped-codes`` (:mod:`tables.codecs.warpcodes`) encodes a :class:`tables.warped.WarpedTable`
(an RGL file), not a Table: its D and σ in float16 and its values as signed-log int16 codes
(each channel against G, differenced along the square), the warp rebuilt on load; each code
is within step/2 in signed log, the total error is measured.
"""

from __future__ import annotations

import time
from typing import Callable

import h5py

from tables.codecs.base import EncodedTable
from tables.codecs.errors import CodecError, CodecFormatError, FitError
from tables.codecs.factored import FactoredBRDF, encode_factored, factored_from_brdf, factored_from_readings
from tables.codecs.fit import FitTable, encode_fit
from tables.codecs.lossless import LosslessTable, encode_lossless
from tables.codecs.lowrank import LowRankTable, encode_lowrank
from tables.codecs.pca import PCABasis, PCATable, build_basis, encode_pca, training_brdfs
from tables.codecs.quantize import QuantizedTable, encode_quantized
from tables.codecs.residual import ResidualBRDF, encode_residual, residual_from_brdf
from tables.codecs.warpcodes import WarpedCodes, encode_warped

#: Encoder of each codec name.
ENCODERS: dict[str, Callable[..., EncodedTable]] = {
    "lossless": encode_lossless, "quantized": encode_quantized, "lowrank": encode_lowrank,
    "pca": encode_pca, "fit": encode_fit, "factored": encode_factored, "residual": encode_residual,
    "warped-codes": encode_warped,
}
#: Encoded-table class of each codec name (what :func:`load` dispatches on).
CLASSES: dict[str, type[EncodedTable]] = {
    c.codec: c for c in (LosslessTable, QuantizedTable, LowRankTable, PCATable, FitTable, FactoredBRDF, ResidualBRDF,
                                        WarpedCodes)
}


def encode(table, codec: str = "lossless", **params) -> EncodedTable:
    """Encode ``table`` with ``codec`` (see the module table); sets ``encode_seconds``.

    Raises
    ------
    CodecError
        Unknown codec name (the message lists the allowed ones) or bad parameters.
    """
    if codec not in ENCODERS:
        raise CodecError(f"unknown codec {codec!r}; allowed {sorted(ENCODERS)}")
    start = time.perf_counter()
    enc = ENCODERS[codec](table, **params)
    enc.nbytes  # runs the HDF5 filters once, so the time covers producing the stored bytes
    enc.encode_seconds = time.perf_counter() - start
    return enc


def load(group: h5py.Group) -> EncodedTable:
    """Read an encoded table written by ``EncodedTable.to_hdf5``."""
    name = group.attrs.get("codec")
    if name not in CLASSES:
        raise CodecFormatError(group.name, f"unknown codec attribute {name!r}; allowed {sorted(CLASSES)}")
    return CLASSES[name].from_hdf5(group)


__all__ = [
    "encode", "load", "ENCODERS", "CLASSES", "EncodedTable", "CodecError", "CodecFormatError", "FitError",
    "LosslessTable", "QuantizedTable", "LowRankTable", "PCATable", "PCABasis", "FitTable",
    "encode_lossless", "encode_quantized", "encode_lowrank", "encode_pca", "encode_fit",
    "build_basis", "training_brdfs", "FactoredBRDF", "encode_factored", "factored_from_brdf",
    "factored_from_readings", "ResidualBRDF", "encode_residual", "residual_from_brdf", "WarpedCodes", "encode_warped",
]
