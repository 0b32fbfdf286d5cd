"""Campaign manifests (TOML): which recordings to analyse, or which scenarios to emulate first,
with their labels and per-item parameter overrides (docs/reference/campaign-manifest.md).

A manifest has a ``[campaign]`` table (name, calibration, default capture duration, outputs),
an optional ``[diagnosis]`` table (the options of ``orbitrig diagnose``), an optional
``[report]`` table (which labels the figures use), and items: ``[[item]]`` entries (one
recording or one scenario each) and ``[[matrix]]`` entries (one scenario template expanded over
the product of its axes, e.g. bearing × speed × repeat).

Overrides (``set``, dotted keys such as ``"run.speed_rpm"``, ``"defect.width_m"`` or
``"sensor.*.noise_rad"``) and ``unset`` (tables to remove, e.g. ``["defect"]`` for a healthy
bearing) are applied to the scenario template's TOML document; the result is written as the
item's own scenario file, which is what gets emulated (through the host path, resource
``sim:<file>``) and hashed. Nothing of ``sim`` is imported here.
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from orbitrig.common import file_sha256
from orbitrig.host.errors import ManifestError

#: bumped when the meaning of a stored result changes (old results are then recomputed)
RESULT_FORMAT = 1

Scalar = str | int | float | bool


# -- TOML writing ----------------------------------------------------------------------------
_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


def _key(k: str) -> str:
    return k if _BARE_KEY.match(k) else json.dumps(k, ensure_ascii=False)


def _value(v: Any, where: str) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        # a JSON string is a valid TOML basic string (same escapes, \\uXXXX included)
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x, where) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_key(k)} = {_value(x, where)}" for k, x in v.items()) + " }"
    raise ManifestError(f"{where}: cannot write a {type(v).__name__} value to TOML")


def _is_table_array(v: Any) -> bool:
    return isinstance(v, list) and bool(v) and all(isinstance(x, dict) for x in v)


def to_toml(doc: dict, where: str = "<document>") -> str:
    """A TOML document (``tomllib``'s data model: tables, arrays of tables, strings, numbers,
    booleans, lists) as text; ``tomllib.loads(to_toml(d)) == d``."""
    out: list[str] = []

    def table(path: list[str], t: dict, header: str | None) -> None:
        plain = [(k, v) for k, v in t.items() if not isinstance(v, dict) and not _is_table_array(v)]
        subs = [(k, v) for k, v in t.items() if isinstance(v, dict) or _is_table_array(v)]
        if header is not None and (plain or not subs):
            if out:
                out.append("")
            out.append(header)
        for k, v in plain:
            out.append(f"{_key(k)} = {_value(v, where)}")
        for k, v in subs:
            p = path + [_key(k)]
            if isinstance(v, dict):
                table(p, v, "[" + ".".join(p) + "]")
            else:
                for item in v:
                    out.append("")
                    out.append("[[" + ".".join(p) + "]]")
                    table(p, item, None)

    table([], doc, None)
    return "\n".join(out).lstrip("\n") + "\n"


# -- overrides -------------------------------------------------------------------------------
def flatten_overrides(table: Any, where: str, prefix: str = "") -> dict[str, Any]:
    """``set`` tables as dotted paths: ``{"run": {"speed_rpm": 200}}`` and
    ``{"run.speed_rpm": 200}`` both give ``{"run.speed_rpm": 200}``."""
    if not isinstance(table, dict):
        raise ManifestError(f"{where}: 'set' must be a table of KEY = VALUE (e.g. "
                            "set = {{ \"run.speed_rpm\" = 300 }})")
    out: dict[str, Any] = {}
    for k, v in table.items():
        path = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flatten_overrides(v, where, path + "."))
        else:
            out[path] = v
    return out


def _walk(doc: dict, parts: list[str], where: str, create: bool) -> list[dict]:
    """The tables a dotted path's parent names (several for ``*`` in an array of tables)."""
    nodes: list[Any] = [doc]
    for i, part in enumerate(parts):
        nxt: list[Any] = []
        for node in nodes:
            if isinstance(node, list):
                names = [str(t.get("name", j + 1)) for j, t in enumerate(node)]
                hit = [t for t, n in zip(node, names) if part in ("*", n)]
                if not hit:
                    raise ManifestError(f"{where}: no entry named '{part}' in "
                                        f"[[{'.'.join(parts[:i])}]] (has: {', '.join(names)})")
                nxt.extend(hit)
            elif isinstance(node, dict):
                if part not in node:
                    if not create:
                        raise ManifestError(f"{where}: the scenario has no "
                                            f"[{'.'.join(parts[:i + 1])}]")
                    node[part] = {}
                child = node[part]
                if not isinstance(child, (dict, list)) or (isinstance(child, list)
                                                          and not _is_table_array(child)):
                    raise ManifestError(f"{where}: '{'.'.join(parts[:i + 1])}' is a value, "
                                        "not a table")
                nxt.append(child)
        nodes = nxt
    out = []
    for n in nodes:
        if isinstance(n, list):
            raise ManifestError(f"{where}: [[{'.'.join(parts)}]] is an array of tables: name an "
                                f"entry ('{'.'.join(parts)}.NAME.key') or all ('.*.')")
        out.append(n)
    return out


def apply_overrides(doc: dict, set_: dict[str, Any], unset: list[str], where: str) -> dict:
    """A copy of a scenario document with ``unset`` tables/keys removed, then ``set`` applied.

    Paths are dotted; inside an array of tables (``[[sensor]]``) the next part is the entry's
    ``name`` or ``*`` for every entry: ``"sensor.s0.noise_rad"``, ``"sensor.*.noise_rad"``."""
    out = copy.deepcopy(doc)
    for path in unset:
        parts = path.split(".")
        for parent in _walk(out, parts[:-1], f"{where}: unset '{path}'", create=False):
            if parts[-1] not in parent:
                raise ManifestError(f"{where}: unset '{path}': the scenario has no such key")
            del parent[parts[-1]]
    for path, val in set_.items():
        parts = path.split(".")
        if not all(parts):
            raise ManifestError(f"{where}: set '{path}': empty part in the dotted key")
        for parent in _walk(out, parts[:-1], f"{where}: set '{path}'", create=True):
            old = parent.get(parts[-1])
            if isinstance(old, dict) or _is_table_array(old):
                raise ManifestError(f"{where}: set '{path}': that is a table; set its keys "
                                    f"('{path}.KEY') or unset it")
            parent[parts[-1]] = val
    return out


# -- the manifest ----------------------------------------------------------------------------
@dataclass
class Calibration:
    """How each item's encoder is calibrated: ``mode`` = "self" (from the item's own recording,
    joint method), "none" (nominal edge angles), "table" (``path``: one calibration table for
    every item) or "reference" (the first item whose labels match ``select`` is calibrated and
    its table applied to the items that share its values of the ``match`` labels)."""

    mode: str = "self"
    path: Path | None = None
    select: dict[str, Scalar] = field(default_factory=dict)
    match: tuple[str, ...] = ()

    def describe(self) -> dict[str, Any]:
        """Plain form (for keys and the summary)."""
        return {"mode": self.mode, "path": str(self.path) if self.path else None,
                "select": self.select, "match": list(self.match)}


@dataclass
class Item:
    """One recording to analyse, or one scenario to emulate then analyse.

    ``scenario_text`` is the derived scenario (template with the overrides applied) for emulated
    items; ``recording`` the file for recorded ones. ``key`` (set by :func:`assign_keys`) is
    the content hash that decides whether a stored result is still valid."""

    id: str
    labels: dict[str, Scalar]
    index: int
    recording: Path | None = None
    scenario: Path | None = None
    scenario_text: str = ""
    overrides: dict[str, Any] = field(default_factory=dict)
    unset: list[str] = field(default_factory=list)
    key: str = ""
    reference: str | None = None      # id of the calibration reference item

    @property
    def kind(self) -> str:
        """"scenario" (emulated first) or "recording"."""
        return "scenario" if self.scenario is not None else "recording"


@dataclass
class Manifest:
    """A parsed campaign manifest (paths resolved relative to the manifest's folder)."""

    path: Path
    name: str
    title: str
    items: list[Item]
    calibration: Calibration
    diagnosis: dict[str, Any]
    report: dict[str, Any]
    outputs: tuple[str, ...] = ("csv", "parquet")
    keep_recordings: bool = True
    pace: str = "fast"
    text: str = ""

    def item(self, item_id: str) -> Item:
        """The item of that id."""
        for it in self.items:
            if it.id == item_id:
                return it
        raise ManifestError(f"{self.path}: no item '{item_id}'")


CAMPAIGN_KEYS = {"name", "title", "calibration", "duration_s", "outputs", "keep_recordings",
                 "id", "pace", "description"}
DIAGNOSIS_KEYS: dict[str, type | tuple[type, ...]] = {
    "bearing": str, "ring": str, "fault_order": float, "search_halfwidth": float,
    "fault_method": (str, int), "harmonics": str, "samples_per_rev": int, "segment_revs": float,
    "probe_notch": list, "orbit_notch": list, "no_probes": bool, "exact": bool,
    "interpolation": str, "rate": float, "ignore_serial": bool}
REPORT_KEYS = {"x", "series", "title", "x_unit"}
ITEM_KEYS = {"id", "recording", "scenario", "labels", "set", "unset", "duration_s"}
MATRIX_KEYS = {"scenario", "labels", "set", "unset", "axis", "duration_s"}
AXIS_KEYS = {"label", "key", "values", "levels"}
#: result columns a label must not shadow
RESERVED = {"id", "key", "status", "error", "kind", "scenario", "recording", "overrides",
            "calibration", "worker"}


def _check_keys(table: Any, allowed: set[str], where: str) -> dict:
    if not isinstance(table, dict):
        raise ManifestError(f"{where}: expected a table")
    bad = sorted(set(table) - allowed)
    if bad:
        raise ManifestError(f"{where}: unknown key '{bad[0]}' (known: "
                            f"{', '.join(sorted(allowed))})")
    return table


def _labels(table: Any, where: str) -> dict[str, Scalar]:
    if table is None:
        return {}
    if not isinstance(table, dict):
        raise ManifestError(f"{where}.labels: expected a table of NAME = value")
    for k, v in table.items():
        if not isinstance(v, (str, int, float, bool)):
            raise ManifestError(f"{where}.labels.{k}: a label is a string, number or boolean")
        if k in RESERVED:
            raise ManifestError(f"{where}.labels.{k}: '{k}' is a result column; rename the label")
    return dict(table)


def _unset(v: Any, where: str) -> list[str]:
    if v is None:
        return []
    if not isinstance(v, list) or not all(isinstance(x, str) for x in v):
        raise ManifestError(f"{where}.unset: expected a list of dotted keys, e.g. [\"defect\"]")
    return list(v)


def _path(base: Path, v: Any, where: str, must_exist: bool = True) -> Path:
    if not isinstance(v, str) or not v:
        raise ManifestError(f"{where}: expected a file path")
    p = Path(v).expanduser()
    p = p if p.is_absolute() else base / p
    if must_exist and not p.is_file():
        raise ManifestError(f"{where} = {v!r}: file {p} not found")
    return p


def _slug(v: Any) -> str:
    s = re.sub(r"[^A-Za-z0-9.+-]+", "-", str(v)).strip("-")
    return s or "x"


def _item_id(fmt: str | None, labels: dict[str, Scalar], index: int, where: str) -> str:
    if fmt is None:
        return "_".join(_slug(v) for v in labels.values()) if labels else f"item{index + 1}"
    try:
        return _slug(fmt.format(**labels, index=index + 1))
    except (KeyError, IndexError, ValueError) as exc:
        raise ManifestError(f"{where}: [campaign].id {fmt!r} cannot be formatted from the labels "
                            f"{sorted(labels)} ({exc})") from None


def _axis_levels(axis: dict, where: str) -> list[tuple[dict[str, Scalar], dict[str, Any],
                                                        list[str]]]:
    """An axis as (labels, set, unset) per level."""
    _check_keys(axis, AXIS_KEYS, where)
    if ("values" in axis) == ("levels" in axis):
        raise ManifestError(f"{where}: give either values = [...] (with label, and key for the "
                            "override) or levels = [{...}, ...]")
    if "values" in axis:
        label, key = axis.get("label"), axis.get("key")
        if not isinstance(label, str):
            raise ManifestError(f"{where}.label: name the label the values go to")
        if key is not None and not isinstance(key, str):
            raise ManifestError(f"{where}.key: a dotted scenario key, e.g. \"run.speed_rpm\"")
        vals = axis["values"]
        if not isinstance(vals, list) or not vals:
            raise ManifestError(f"{where}.values: expected a non-empty list")
        return [(_labels({label: v}, where), {key: v} if key else {}, []) for v in vals]
    levels = axis["levels"]
    if not isinstance(levels, list) or not levels or not all(isinstance(x, dict) for x in levels):
        raise ManifestError(f"{where}.levels: expected a list of tables")
    out = []
    for j, lv in enumerate(levels):
        w = f"{where}.levels[{j + 1}]"
        lv = dict(lv)
        s = flatten_overrides(lv.pop("set", {}), w)
        u = _unset(lv.pop("unset", None), w)
        out.append((_labels(lv, w), s, u))
    return out


def _calibration(v: Any, base: Path, where: str) -> Calibration:
    if v is None or v == "self":
        return Calibration("self")
    if v == "none":
        return Calibration("none")
    if isinstance(v, str):
        return Calibration("table", path=_path(base, v, where))
    if isinstance(v, dict):
        _check_keys(v, {"reference", "match"}, where)
        sel = v.get("reference")
        if not isinstance(sel, dict) or not sel:
            raise ManifestError(f"{where}.reference: the labels of the reference item, e.g. "
                                "{ bearing = \"healthy\", repeat = 1 }")
        match = v.get("match", [])
        if not isinstance(match, list) or not all(isinstance(m, str) for m in match):
            raise ManifestError(f"{where}.match: a list of label names, e.g. [\"speed_rpm\"]")
        return Calibration("reference", select=_labels(sel, where), match=tuple(match))
    raise ManifestError(f"{where}: \"self\", \"none\", a calibration table file or "
                        "{ reference = { LABEL = value, ... } }")


def _load_scenario(path: Path, where: str) -> dict:
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise ManifestError(f"{where}: cannot read the scenario {path} ({exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ManifestError(f"{where}: scenario {path} is not valid TOML ({exc})") from None


def _derive(template: Path, doc: dict, set_: dict, unset: list[str], duration: Any,
            where: str, item_where: str) -> tuple[str, dict]:
    if duration is not None:
        if not isinstance(duration, (int, float)) or isinstance(duration, bool) or duration <= 0:
            raise ManifestError(f"{where}.duration_s: give seconds > 0")
        set_ = {"run.duration_s": float(duration), **set_}
    new = apply_overrides(doc, set_, unset, item_where)
    head = (f"# derived by orbitrig campaign from {template.name}\n"
            + "".join(f"# set {k} = {_value(v, item_where)}\n" for k, v in set_.items())
            + "".join(f"# unset {k}\n" for k in unset))
    return head + to_toml(new, item_where), set_


def load_manifest(path: str | Path) -> Manifest:
    """Read and validate a manifest and expand its items (:class:`ManifestError` if bad)."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ManifestError(f"{p}: cannot read the manifest ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise ManifestError(f"{p}: not a text file (a manifest is UTF-8 TOML)") from None
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ManifestError(f"{p}: not valid TOML ({exc})") from None
    base = p.resolve().parent
    _check_keys(doc, {"campaign", "diagnosis", "report", "item", "matrix"}, str(p))
    camp = _check_keys(doc.get("campaign", {}), CAMPAIGN_KEYS, f"{p}: [campaign]")
    diag = _check_keys(doc.get("diagnosis", {}), set(DIAGNOSIS_KEYS), f"{p}: [diagnosis]")
    for k, v in diag.items():
        typ = DIAGNOSIS_KEYS[k]
        ok = (isinstance(v, (int, float)) and not isinstance(v, bool)) if typ is float else \
            isinstance(v, typ) and not (typ is int and isinstance(v, bool))
        if not ok:
            raise ManifestError(f"{p}: [diagnosis].{k}: wrong type ({v!r}); "
                                "see docs/reference/campaign-manifest.md")
    report = _check_keys(doc.get("report", {}), REPORT_KEYS, f"{p}: [report]")
    outputs = camp.get("outputs", ["csv", "parquet"])
    if not isinstance(outputs, list) or not outputs or not set(outputs) <= {"csv", "parquet"}:
        raise ManifestError(f"{p}: [campaign].outputs: a list of \"csv\" and/or \"parquet\"")
    pace = camp.get("pace", "fast")
    if not isinstance(pace, (str, int, float)) or isinstance(pace, bool):
        raise ManifestError(f"{p}: [campaign].pace: \"fast\", \"realtime\" or a factor")
    id_fmt = camp.get("id")
    if id_fmt is not None and not isinstance(id_fmt, str):
        raise ManifestError(f"{p}: [campaign].id: a format string over the labels, e.g. "
                            "\"{bearing}-{speed_rpm}rpm-r{repeat}\"")
    default_duration = camp.get("duration_s")

    raw: list[dict[str, Any]] = []
    templates: dict[Path, dict] = {}

    def template(sp: Path, where: str) -> dict:
        if sp not in templates:
            templates[sp] = _load_scenario(sp, where)
        return templates[sp]

    items_doc = doc.get("item", [])
    matrices = doc.get("matrix", [])
    if not isinstance(items_doc, list) or not isinstance(matrices, list):
        raise ManifestError(f"{p}: items are [[item]] and [[matrix]] arrays of tables")
    for i, it in enumerate(items_doc):
        where = f"{p}: [[item]] #{i + 1}"
        _check_keys(it, ITEM_KEYS, where)
        if ("recording" in it) == ("scenario" in it):
            raise ManifestError(f"{where}: give either recording = \"REC.h5\" or scenario = "
                                "\"S.toml\"")
        labels = _labels(it.get("labels"), where)
        entry: dict[str, Any] = {"labels": labels, "where": where, "id": it.get("id")}
        if "recording" in it:
            if "set" in it or "unset" in it or "duration_s" in it:
                raise ManifestError(f"{where}: set/unset/duration_s apply to scenarios, not to "
                                    "recordings")
            entry["recording"] = _path(base, it["recording"], f"{where}.recording")
        else:
            sp = _path(base, it["scenario"], f"{where}.scenario")
            entry.update(scenario=sp, set=flatten_overrides(it.get("set", {}), where),
                         unset=_unset(it.get("unset"), where),
                         duration=it.get("duration_s", default_duration))
            template(sp, where)
        raw.append(entry)
    for i, m in enumerate(matrices):
        where = f"{p}: [[matrix]] #{i + 1}"
        _check_keys(m, MATRIX_KEYS, where)
        if "scenario" not in m:
            raise ManifestError(f"{where}: missing scenario = \"TEMPLATE.toml\"")
        sp = _path(base, m["scenario"], f"{where}.scenario")
        template(sp, where)
        axes = m.get("axis", [])
        if not isinstance(axes, list) or not axes:
            raise ManifestError(f"{where}: needs one or more [[matrix.axis]]")
        levels = [_axis_levels(a, f"{where} [[matrix.axis]] #{j + 1}") for j, a in enumerate(axes)]
        common_labels = _labels(m.get("labels"), where)
        common_set = flatten_overrides(m.get("set", {}), where)
        common_unset = _unset(m.get("unset"), where)
        for combo in itertools.product(*levels):
            labels = dict(common_labels)
            s = dict(common_set)
            u = list(common_unset)
            for lab, ss, uu in combo:
                labels.update(lab)
                s.update(ss)
                u.extend(uu)
            raw.append({"labels": labels, "where": where, "id": None, "scenario": sp,
                        "set": s, "unset": u, "duration": m.get("duration_s", default_duration)})
    if not raw:
        raise ManifestError(f"{p}: no [[item]] or [[matrix]]: nothing to do")

    items: list[Item] = []
    seen: dict[str, str] = {}
    for i, e in enumerate(raw):
        iid = _slug(e["id"]) if e.get("id") else _item_id(id_fmt, e["labels"], i, e["where"])
        if iid in seen:
            raise ManifestError(f"{p}: two items get the id '{iid}' ({seen[iid]} and {e['where']});"
                                " give distinct labels or an [campaign].id format")
        seen[iid] = e["where"]
        it = Item(id=iid, labels=e["labels"], index=i)
        if "recording" in e:
            it.recording = e["recording"]
        else:
            it.scenario = e["scenario"]
            it.unset = e["unset"]
            it.scenario_text, it.overrides = _derive(
                e["scenario"], templates[e["scenario"]], e["set"], e["unset"], e["duration"],
                e["where"], f"{e['where']} (item {iid})")
        items.append(it)
    names = {k for it in items for k in it.labels}
    for what in ("x", "series"):
        if what in report and report[what] not in names:
            raise ManifestError(f"{p}: [report].{what} = {report[what]!r}: no item has that label "
                                f"(labels: {', '.join(sorted(names)) or 'none'})")
    cal = _calibration(camp.get("calibration"), base, f"{p}: [campaign].calibration")
    if cal.mode == "reference":
        _assign_references(items, cal, str(p))
    return Manifest(path=p, name=str(camp.get("name", p.stem)),
                    title=str(camp.get("title", camp.get("name", p.stem))), items=items,
                    calibration=cal, diagnosis=dict(diag), report=dict(report),
                    outputs=tuple(outputs), keep_recordings=bool(camp.get("keep_recordings", True)),
                    pace=str(pace), text=text)


def _assign_references(items: list[Item], cal: Calibration, where: str) -> None:
    refs = [it for it in items if all(it.labels.get(k) == v for k, v in cal.select.items())]
    if not refs:
        raise ManifestError(f"{where}: [campaign].calibration: no item has the labels "
                            f"{cal.select}")
    for m in cal.match:
        if any(m not in it.labels for it in items):
            raise ManifestError(f"{where}: [campaign].calibration.match: label '{m}' is missing "
                                "from some items")
    by_group: dict[tuple, Item] = {}
    for r in refs:
        by_group.setdefault(tuple(r.labels[m] for m in cal.match), r)
    for it in items:
        g = tuple(it.labels[m] for m in cal.match)
        if g not in by_group:
            raise ManifestError(f"{where}: [campaign].calibration: no reference item for "
                                + ", ".join(f"{m} = {v!r}" for m, v in zip(cal.match, g)))
        ref = by_group[g]
        it.reference = None if ref is it else ref.id


# -- content keys ----------------------------------------------------------------------------
def _file_sha256(path: Path) -> str:
    """SHA-256 of a file (hex); :class:`ManifestError` naming it if it cannot be read."""
    try:
        return file_sha256(path)
    except OSError as exc:
        raise ManifestError(f"{path}: cannot read ({exc.strerror})") from None


def assign_keys(man: Manifest, version: str = "") -> None:
    """Set each item's content key: a hash of what it computes from (the derived scenario text
    or the recording's bytes, the calibration source, the diagnosis options, the result format
    and orbitrig's version). Labels and ids are not part of it: relabelling reuses results."""
    cal = man.calibration.describe()
    if man.calibration.mode == "table" and man.calibration.path is not None:
        cal["table_sha256"] = _file_sha256(man.calibration.path)
    common = {"format": RESULT_FORMAT, "orbitrig": version, "diagnosis": man.diagnosis,
              "calibration": cal, "pace": man.pace}
    digests: dict[str, str] = {}
    for it in man.items:
        src = ({"scenario": it.scenario_text} if it.kind == "scenario"
               else {"recording_sha256": _file_sha256(it.recording)})  # type: ignore[arg-type]
        digests[it.id] = hashlib.sha256(json.dumps(
            {**common, **src}, sort_keys=True, default=str).encode()).hexdigest()
    for it in man.items:
        extra = digests[it.reference] if it.reference else ""
        it.key = hashlib.sha256((digests[it.id] + extra).encode()).hexdigest()[:20]
