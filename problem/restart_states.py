"""The incumbent's saved states that candidates restart from, kept per process.

A candidate restarted at ``x`` continues the incumbent's run from its state saved at ``x``, with
the incumbent's samples before ``x`` as its history (``fem.dynamics.simulate(state=,
history=)``). All restart positions of one incumbent (per speed, precision and global values)
come from one run (``fem.dynamics.simulate_saving``), and a process that did not run it can take
the states from one that did (:meth:`RestartStore.share`, ``inverse.mpi_evaluator``): the
states are the same bits wherever they are computed, so the candidates' results are too.
"""

from __future__ import annotations

import hashlib
import pickle
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np
import xarray as xr

from fem.dynamic_state import DynamicState

__all__ = ["RestartBase", "RestartStore", "history_of", "restart_key"]


@dataclass(frozen=True)
class RestartBase:
    """An incumbent's state saved at a restart point and its samples before it.

    state : the saved :class:`~fem.dynamic_state.DynamicState`.
    history : the incumbent run's per-step variables (``time`` dimension) from the start to at
        least the state's step; several states of one run share one history.
    """

    state: DynamicState
    history: xr.Dataset

    @property
    def n_history(self) -> int:
        """Samples of the history a restart at this state keeps (steps 0..state.step)."""
        return int(self.state.step) + 1


def restart_key(
    incumbent_full: np.ndarray, restart_x: float, float64: bool, speed_kmh=None, g=None
) -> bytes:
    """The key of an incumbent's state: its geometry (m), global deviations ``g`` (1), the
    restart point (m), the precision of the rows and the speed (km/h; None: the case's)."""
    h = hashlib.sha256(np.ascontiguousarray(incumbent_full, dtype=float).tobytes())
    if g is not None and np.any(g):
        h.update(b"globals" + np.ascontiguousarray(g, dtype=float).tobytes())
    h.update(np.float64(restart_x).tobytes())
    h.update(b"f64" if float64 else b"f32")
    if speed_kmh is not None:
        h.update(np.float64(speed_kmh).tobytes())
    return h.digest()


def history_of(run: xr.Dataset, n_samples: int | None = None) -> xr.Dataset:
    """The per-step variables of ``run`` a restart prepends (the filtered force is recomputed;
    the result's other variables are dropped), the first ``n_samples`` of them (all: None)."""
    keep = [k for k in run.data_vars if "time" in run[k].dims and k != "contact_force_filtered"]
    hist = run[keep]
    if n_samples is not None and n_samples < hist.sizes["time"]:
        hist = hist.isel(time=slice(0, int(n_samples)))
    return hist


class RestartStore:
    """Restart bases by key (bytes), least recently used dropped past ``capacity`` entries."""

    def __init__(self, capacity: int = 4):
        self.base_capacity = self.capacity = int(capacity)
        self._items: OrderedDict[bytes, RestartBase] = OrderedDict()

    def __contains__(self, key: bytes) -> bool:
        return key in self._items

    def __len__(self) -> int:
        return len(self._items)

    def get(self, key: bytes) -> RestartBase | None:
        base = self._items.get(key)
        if base is not None:
            self._items.move_to_end(key)
        return base

    def put(self, key: bytes, base: RestartBase) -> None:
        self._items[key] = base
        self._items.move_to_end(key)
        while len(self._items) > self.capacity:
            self._items.popitem(last=False)

    def reserve(self, n: int) -> None:
        """Keep at least ``n`` entries until the next call (a batch's restart points must all
        stay; then the store shrinks back towards its base capacity)."""
        self.capacity = max(self.base_capacity, int(n))

    def share(self, keys) -> dict[bytes, RestartBase]:
        """The bases of ``keys`` to send to another process: the bases of one run share one
        history, cut to the last sample any of them keeps (one copy in the message)."""
        out: dict[bytes, RestartBase] = {}
        runs: dict[int, list[bytes]] = {}
        for k in dict.fromkeys(keys):
            runs.setdefault(id(self._items[k].history), []).append(k)
        for ks in runs.values():
            bases = [self._items[k] for k in ks]
            n = max(b.n_history for b in bases)
            hist = history_of(bases[0].history, n)
            for k, b in zip(ks, bases, strict=True):
                out[k] = RestartBase(b.state, hist)
        return out


def message_bytes(obj) -> int:
    """Bytes of ``obj`` pickled as mpi4py sends it (highest protocol)."""
    return len(pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL))


def state_bytes(state: DynamicState) -> int:
    """Bytes of a state's arrays (B)."""
    return int(sum(v.nbytes for v in vars(state).values() if isinstance(v, np.ndarray)))
