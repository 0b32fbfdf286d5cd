"""Flattening ``orbitrig diagnose --json``'s object into one table row: nested keys joined
with ``_``, so the trend's columns are the diagnosis' keys whatever they are.

Rules (applied recursively; ``key`` is the joined name so far):

* a mapping: each item as ``key_name``;
* a number, bool, text or None: one column ``key``;
* a list of numbers: one column per entry, ``key_0``, ``key_1``, …;
* a list of rows whose first entries are distinct whole numbers (``harmonic_energy``'s
  ``[k, E+, E-]``): ``key_<first>_<i>`` for the row's other entries i = 1, 2, … (so
  ``harmonic_energy_2_1`` is the energy of harmonic 2 at +2·f0, ``harmonic_energy_2_2`` at −2·f0);
* a list of mappings: each as ``key_<label>_…`` where the label is the mapping's ``name``,
  ``fault``, ``channel``, ``kind``, ``label`` or ``id`` text (the first present:
  ``bearing_faults_inner_snr_db``, ``envelope_acc_band_hz_0``); where that label repeats in
  the list, all of those texts joined (``bearing_faults_inner_acc1_…``), and the index where
  even that repeats (or none is present);
* anything else (lists of text, lists of ranges, empty lists): one text column holding the
  value's JSON.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from typing import Any

#: the text entries of a mapping in a list that name it (first present wins)
LABEL_KEYS = ("name", "fault", "channel", "kind", "label", "id")


def _scalar(v: Any) -> bool:
    return v is None or isinstance(v, (bool, int, float, str))


def _number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _label(v: Any) -> str:
    return str(v).replace(" ", "_")


def flatten(obj: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """``obj`` as one flat row (see the module docstring); non-finite floats become None."""
    out: dict[str, Any] = {}
    _into(out, prefix, obj)
    return out


def _into(out: dict[str, Any], key: str, v: Any) -> None:
    if hasattr(v, "item") and callable(v.item) and getattr(v, "shape", None) == ():
        v = v.item()                     # numpy scalar
    if isinstance(v, Mapping):
        for k, x in v.items():
            _into(out, f"{key}_{k}" if key else str(k), x)
        return
    if _scalar(v):
        out[key] = None if isinstance(v, float) and not math.isfinite(v) else v
        return
    if isinstance(v, (list, tuple)):
        items = [x.item() if hasattr(x, "item") and getattr(x, "shape", None) == () else x
                 for x in v]
        if items and all(_number(x) for x in items):
            for i, x in enumerate(items):
                _into(out, f"{key}_{i}", x)
            return
        if items and all(isinstance(r, (list, tuple)) and len(r) > 1 and
                         isinstance(r[0], int) and not isinstance(r[0], bool) for r in items) \
                and len({r[0] for r in items}) == len(items):
            for r in items:
                for i, x in enumerate(r[1:], start=1):
                    _into(out, f"{key}_{r[0]}_{i}", x)
            return
        if items and all(isinstance(r, Mapping) for r in items):
            for name, used, r in _labelled(items):
                _into(out, f"{key}_{name}", {k: x for k, x in r.items() if k not in used})
            return
    out[key] = json.dumps(v, default=str)


def _labelled(items: list[Any]) -> list[tuple[str, set[str], Any]]:
    """(label, the keys it came from, item) of each mapping of a list (module docstring)."""
    def first(r: Mapping[str, Any]) -> list[str]:
        k = next((k for k in LABEL_KEYS if isinstance(r.get(k), str)), None)
        return [] if k is None else [k]

    def every(r: Mapping[str, Any]) -> list[str]:
        return [k for k in LABEL_KEYS if isinstance(r.get(k), str)]

    for pick in (first, every):
        keys = [pick(r) for r in items]
        names = ["_".join(_label(r[k]) for k in ks) for r, ks in zip(items, keys)]
        if all(names) and len(set(names)) == len(names):
            return [(n, set(ks), r) for n, ks, r in zip(names, keys, items)]
    return [(str(i), set(), r) for i, r in enumerate(items)]
