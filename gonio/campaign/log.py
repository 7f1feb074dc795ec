"""The campaign's measurement log as the runner sees it: append as readings arrive, replay on resume.

Rows go to :class:`tables.store.CampaignStore` (created on the first reading, when the
channel count is known).  The runner appends measurements as they arrive (one log batch per
reading by default, ``[output] flush_every``), a calibration as one batch of
``FLAG_CALIBRATION`` rows; each append is flushed, so ``kill -9`` loses at most the
readings not yet appended.  On resume the verified prefix is read back: the
j-th calibration batch answers the plan's j-th ``Calibrate``, and a ``Measure`` gets back
the logged reading of its pose (:meth:`CampaignLog.logged_measure`), whatever order the
resumed plan measures its batch in.
"""

from __future__ import annotations

import json
import os
import pathlib
from typing import Any, Mapping

import numpy as np
from numpy.typing import NDArray

from gonio.campaign.plan import calibration_groups
from gonio.errors import CampaignError
from gonio.instrument import Measurement
from tables.errors import StoreError
from tables.store import (
    FLAG_BLIND, FLAG_CALIBRATION, FLAG_DARK, FLAG_RETRIED, FLAG_SATURATED, CampaignReader, CampaignStore, new_batch,
)

#: Reading flags -> log flag bits.
FLAG_BITS = {"OVER": FLAG_SATURATED, "BLIND": FLAG_BLIND, "DARK": FLAG_DARK}


def row_flags(m: Measurement, calibration: bool = False) -> int:
    """Log flag bits of a measurement."""
    bits = sum(bit for name, bit in FLAG_BITS.items() if name in m.flags)
    return bits | (FLAG_CALIBRATION if calibration else 0) | (FLAG_RETRIED if m.retried else 0)


def pose_key(pose: Any) -> tuple[int, ...]:
    """Hashable key of a commanded pose: the four angles in whole motor steps (1 µrad)."""
    return tuple(int(round(float(x) * 1e6)) for x in pose)


class CampaignLog:
    """Writer and replayer of one campaign file.

    Parameters
    ----------
    path : path of the HDF5 file
    spec : the campaign spec (stored; a resume checks it did not change)
    seed : stored for provenance
    resume : continue an existing file (a missing one starts fresh)
    """

    def __init__(self, path: str | os.PathLike, spec: Mapping[str, Any], seed: int, resume: bool) -> None:
        self.path = pathlib.Path(path)
        self.spec = json.loads(json.dumps(spec, sort_keys=True, default=str))
        self.seed = seed
        self.store: CampaignStore | None = None
        #: Channel wavelengths recorded when the file is created (None: not spectral).
        self.wavelengths_nm: Any = None
        rows = np.zeros(0)
        if self.path.exists():
            if not resume:
                raise CampaignError(f"{self.path} exists; resume it with --resume or choose another output file")
            self._refuse_other_spec()  # read-only first: a refused resume leaves the file as it was
            self.store = CampaignStore.open(self.path)
            try:
                self._check_spec(self.store.spec)
            except CampaignError:
                self.store.close()
                raise
            rows = self.store.readings()
        self.replayed = rows
        cal = (rows["flags"] & FLAG_CALIBRATION) != 0 if len(rows) else np.zeros(0, bool)
        self.measures = rows[~cal] if len(rows) else rows
        self.calibrations = calibration_groups(rows) if len(rows) else []
        self._by_pose: dict[tuple, list[int]] = {}
        for k in range(len(self.measures) - 1, -1, -1):
            self._by_pose.setdefault(pose_key(self.measures[k]["commanded"]), []).append(k)
        #: Instrument time already spent by earlier sessions (s).
        self.t_base = float(rows["t_instrument"][-1]) if len(rows) else 0.0

    def _refuse_other_spec(self) -> None:
        """Raise CampaignError if the file was started by another spec (when it can be read as is)."""
        try:
            with CampaignReader(self.path) as reader:
                stored = reader.spec
        except StoreError:
            return  # left open by a killed writer: CampaignStore.open recovers it, then we compare
        self._check_spec(stored)

    def _check_spec(self, stored: Mapping[str, Any]) -> None:
        if stored != self.spec:
            raise CampaignError(f"{self.path} was started by a different campaign spec; refusing to resume")

    # -- replay ----------------------------------------------------------------------------
    def logged_measure(self, pose: Any) -> NDArray | None:
        """The first logged, not yet replayed row measured at ``pose``, or None.

        Rows are found by pose, not by sequence number, so a resumed plan whose batches are
        ordered differently (a scheduler with a wall-time budget) still gets every logged
        reading back exactly once.
        """
        rows = self._by_pose.get(pose_key(pose))
        return self.measures[rows.pop()] if rows else None

    @property
    def unreplayed(self) -> int:
        """Logged measurements the plan has not asked for (yet)."""
        return sum(len(v) for v in self._by_pose.values())

    def logged_calibration(self, k: int) -> NDArray | None:
        """The rows of the k-th calibration, or None."""
        return self.calibrations[k] if k < len(self.calibrations) else None

    # -- writing ---------------------------------------------------------------------------
    def append(self, ms: list[Measurement], t_instrument: list[float], calibration: bool = False) -> None:
        """Log readings (one batch) and flush them."""
        if not ms:
            return
        channels = int(ms[0].value.shape[0])
        if self.store is None:
            wl = self.wavelengths_nm
            wl = wl if wl is not None and len(wl) == channels else None
            self.store = CampaignStore.create(self.path, channels, spec=self.spec, seed=self.seed, wavelengths_nm=wl)
        rows = new_batch(
            len(ms), self.store.channels,
            commanded=np.array([m.pose for m in ms]), actual=np.array([m.actual for m in ms]),
            value=np.array([m.value for m in ms]), uncertainty=np.array([m.uncertainty for m in ms]),
            range=[m.gain_range for m in ms], flags=[row_flags(m, calibration) for m in ms],
            t_instrument=t_instrument,
        )
        self.store.append(rows)

    def readings(self) -> NDArray:
        """Every row logged so far (replayed and new)."""
        return self.store.readings() if self.store is not None else self.replayed

    def close(self) -> None:
        if self.store is not None:
            self.store.close()

    def __enter__(self) -> "CampaignLog":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


__all__ = ["CampaignLog", "row_flags", "pose_key", "FLAG_BITS"]
