"""Campaign files: the distributions of a Monte-Carlo robustness campaign over a base scenario, validated on load.

A campaign is a TOML file laid out like the scenario it starts from (``orchestrator/campaigns/default.toml``): the
base scenario (a preset name, a scenario file relative to the campaign file, or the scenario's table itself), the
variant(s), the engine, the number of cases, the seed, the stop time, when a case counts as settled, and for each
varied field a distribution:

* ``[initial]``: ``x``, ``y`` and either ``theta`` (the heading) or ``heading_error`` (e1(0) = theta_d(0) - theta0,
  eq. (2)), each a number (fixed) or ``[lower, upper]`` (uniform);
* ``[perturbations.<kind>]`` for ``constant``, ``sinusoid``, ``piecewise_random``: d1 and d2 each draw one of the
  kinds given (equally likely) and its parameters; every range keeps -d_max <= d_i(t) <= d_max, the admissible set
  of eq. (1) with correction 3;
* ``[reference.<kind>]`` for ``figure_eight`` (``ax``, ``ay``, ``wx`` and ``wy`` or ``wy_over_wx``, ``cx``, ``cy``),
  ``circle`` (``radius``, ``speed`` = v_d, ``phase``, ``cx``, ``cy``, ``direction``) and ``table`` (waypoints from
  ``file``, relative to the campaign file, or inline ``t``, ``x``, ``y``; ``periodic``; ``scale`` multiplies the
  positions, ``time_scale`` the times): one kind per case.

Sampling is a pure function of (seed, case index): case i draws from ``numpy.random.default_rng([seed, i])`` in a
fixed order, so a rerun, a resumed campaign and one case run alone all see the same numbers.  Every invalid value
raises ``CampaignError`` (a ``fmu_src.validation.DocumentError``, whose rules it shares with the scenario) with one
line naming the field and the rule (exit status 2 on the command line).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from fmu_src import validation
from fmu_src.design_document import VARIANTS
from fmu_src.reference import reference_from_dict
from fmu_src.scenario import Scenario, ScenarioError, read_waypoints
from fmu_src.scenario import preset_names as scenario_presets
from fmu_src.validation import MAX_MAGNITUDE, MAX_SAMPLING_SEED, MAX_SEED, DocumentError, exact, show

from . import ENGINES
from .summary import SETTLING_THRESHOLDS

#: most cases in one campaign (the default has 1,000)
MAX_CASES = 1_000_000
#: longest campaign name: it becomes part of ``results/campaign-<name>`` and of the reproducers' scenario names
MAX_NAME_LENGTH = 40
PERTURBATION_KINDS = {
    "constant": ("value",),
    "sinusoid": ("offset", "amplitude", "frequency", "phase"),
    "piecewise_random": ("range", "hold"),
}
REFERENCE_KINDS = {
    "figure_eight": ("ax", "ay", "wx", "wy", "wy_over_wx", "cx", "cy"),
    "circle": ("radius", "speed", "phase", "cx", "cy", "direction"),
    "table": ("file", "t", "x", "y", "periodic", "scale", "time_scale"),
}
#: the directions a circle may run in, and the sign of its omega
DIRECTIONS = {"counter-clockwise": (1.0,), "clockwise": (-1.0,), "both": (1.0, -1.0)}
_TOP = {"name", "description", "scenario", "variants", "engine", "cases", "seed", "stop_time", "case_timeout",
        "criteria", "initial", "perturbations", "reference"}


class CampaignError(DocumentError):
    """An invalid campaign file or value; one line naming the field (or the file) and the rule."""


def _number(path: str, value, integer: bool = False) -> float:
    """``validation.number``, refusing with a ``CampaignError``."""
    return validation.number(path, value, integer, CampaignError)


@dataclass(frozen=True)
class Range:
    """A campaign distribution of one real field: uniform on [low, high], or the fixed value low when low == high."""

    low: float
    high: float

    @classmethod
    def parse(cls, path: str, value) -> "Range":
        if isinstance(value, list):
            if len(value) != 2:
                raise CampaignError(f"{path}: expected a number or [lower, upper], got a list of {len(value)}")
            lo, hi = (_number(f"{path}[{i}]", v) for i, v in enumerate(value))
            if not lo < hi:
                raise CampaignError(f"{path}: the range is empty or inverted (lower {exact(lo)} must be < upper "
                                    f"{exact(hi)}; "
                                    "give a number for a fixed value)")
            return cls(lo, hi)
        x = _number(path, value)
        return cls(x, x)

    def draw(self, rng: np.random.Generator) -> float:
        return self.low if self.low == self.high else float(rng.uniform(self.low, self.high))

    def within(self, path: str, lo: float, hi: float, rule: str) -> None:
        if self.low < lo or self.high > hi:
            raise CampaignError(f"{path}: must lie in [{exact(lo)}, {exact(hi)}] ({rule}), got [{exact(self.low)}, "
                                f"{exact(self.high)}]")

    def to_toml(self):
        return self.low if self.low == self.high else [self.low, self.high]


def _table(path: str, value, allowed) -> dict:
    if not isinstance(value, dict):
        raise CampaignError(f"{path}: expected a table, got {show(value)}")
    unknown = [k for k in value if k not in allowed]
    if unknown:
        raise CampaignError(f"{path}: unknown key(s) {', '.join(map(show, unknown))}; allowed: {', '.join(allowed)}")
    return value


def _ranges(path: str, table: dict, keys, required=()) -> dict[str, Range]:
    missing = [k for k in required if k not in table]
    if missing:
        raise CampaignError(f"{path}: missing key(s) {', '.join(missing)}")
    return {k: Range.parse(f"{path}.{k}", table[k]) for k in keys if k in table and k != "direction"}


@dataclass(frozen=True)
class Campaign:
    """A validated campaign (see the module docstring); ``load`` reads one, ``with_overrides`` changes it."""

    name: str
    description: str
    base: Scenario
    variants: tuple[str, ...]
    engine: str
    cases: int
    seed: int
    stop_time: float
    case_timeout: float
    criteria: tuple[tuple[float, float], ...]
    initial: dict
    perturbations: dict
    reference: dict

    # ------------------------------------------------------------------------------------------- construction
    @classmethod
    def from_dict(cls, data: dict, folder: Path | None = None) -> "Campaign":
        """Validate the TOML layout ``data``; a scenario file named in it is read relative to ``folder``."""
        _table("campaign", data, _TOP)
        missing = [k for k in ("name", "scenario", "cases", "seed") if k not in data]
        if missing:
            raise CampaignError(f"campaign: missing key(s) {', '.join(missing)}")
        name = validation.name(data["name"], MAX_NAME_LENGTH, "results/campaign-<name>", CampaignError)
        description = data.get("description", "")
        if not isinstance(description, str):
            raise CampaignError(f"description: expected a string, got {show(description)}")
        base = _base_scenario(data["scenario"], folder)
        variants = data.get("variants", ["corrected"])
        if (not isinstance(variants, list) or not variants or any(v not in VARIANTS for v in variants)
                or len(set(variants)) != len(variants)):
            raise CampaignError(f"variants: expected a list of distinct variants among {', '.join(VARIANTS)}, "
                                f"got {show(variants)}")
        engine = data.get("engine", "in-process")
        if engine not in ENGINES:
            raise CampaignError(f"engine: must be one of {', '.join(ENGINES)}, got {show(engine)}")
        cases = _number("cases", data["cases"], integer=True)
        if not 1 <= cases <= MAX_CASES:
            raise CampaignError(f"cases: must lie in [1, {MAX_CASES}], got {cases}")
        seed = validation.seed("seed", data["seed"], MAX_SAMPLING_SEED, CampaignError)
        stop_time = _number("stop_time", data.get("stop_time", base.stop_time))
        try:
            base = base.replace(stop_time=stop_time)
        except ScenarioError as exc:
            raise CampaignError(f"stop_time: {exc}") from None
        timeout = validation.positive("case_timeout", data.get("case_timeout", 600.0), " [s]", CampaignError)
        criteria = _criteria(data.get("criteria", {}))
        initial = _initial(data.get("initial", {}), base)
        perturbations = _perturbations(data.get("perturbations", {}), base.d_max)
        reference = _reference(data.get("reference", {}), base, folder)
        return cls(name=name, description=description, base=base, variants=tuple(variants), engine=engine,
                   cases=cases, seed=seed, stop_time=stop_time, case_timeout=timeout, criteria=criteria,
                   initial=initial, perturbations=perturbations, reference=reference)

    def with_overrides(self, variant: str | None = None, engine: str | None = None, cases: int | None = None,
                       seed: int | None = None, stop_time: float | None = None) -> "Campaign":
        """The campaign with the command line's overrides applied, validated by the same rules."""
        data = self.to_dict()
        for key, value in (("variants", None if variant is None else [variant]), ("engine", engine),
                           ("cases", cases), ("seed", seed), ("stop_time", stop_time)):
            if value is not None:
                data[key] = value
        return Campaign.from_dict(data)

    def to_dict(self) -> dict:
        """The TOML layout, self-contained (the base scenario as a table): ``from_dict`` gives the campaign back."""
        def ranges(table: dict) -> dict:
            return {k: (v.to_toml() if isinstance(v, Range) else v) for k, v in table.items()}

        return {
            "name": self.name, "description": self.description, "variants": list(self.variants),
            "engine": self.engine, "cases": self.cases, "seed": self.seed, "stop_time": self.stop_time,
            "case_timeout": self.case_timeout,
            "criteria": {"settling": [{"threshold": thr, "by": by} for thr, by in self.criteria]},
            "initial": ranges(self.initial),
            "perturbations": {kind: ranges(t) for kind, t in self.perturbations.items()},
            "reference": {kind: ({**t["waypoints"], "scale": t["scale"].to_toml(),
                                  "time_scale": t["time_scale"].to_toml()} if kind == "table" else ranges(t))
                          for kind, t in self.reference.items()},
            "scenario": self.base.to_dict(),
        }

    # ------------------------------------------------------------------------------------------- sampling
    def sample(self, index: int) -> dict:
        """The sampled fields of case ``index``: ``pose`` [x0, y0, theta0], ``d1``, ``d2`` (perturbation tables)
        and ``reference`` (a reference table), a pure function of (seed, index).

        Draw order: x0, y0, the reference, the heading (or e1(0), which needs the reference's theta_d(0)), d1, d2.
        """
        if not 0 <= index < self.cases:
            raise IndexError(f"case {index} outside [0, {self.cases})")
        rng = np.random.default_rng([self.seed, index])
        ini = self.initial
        x0, y0 = ini["x"].draw(rng), ini["y"].draw(rng)
        reference, reference_draws = self._reference(rng)
        if "theta" in ini:
            theta0 = ini["theta"].draw(rng)
        else:
            theta0 = _reference_heading(reference) - ini["heading_error"].draw(rng)
        d1, d2 = self._perturbation(rng), self._perturbation(rng)
        return {"pose": [x0, y0, theta0], "d1": d1, "d2": d2, "reference": reference,
                "reference_draws": reference_draws}

    def scenario_dict(self, index: int) -> dict:
        """The scenario of case ``index`` in the TOML layout (``Scenario.from_dict`` validates it)."""
        s = self.sample(index)
        data = self.base.to_dict()
        data["name"] = case_name(self.name, index)
        data["description"] = f"case {index} of campaign {self.name} (seed {self.seed})"
        data["initial"]["pose"] = s["pose"]
        data["perturbations"]["d1"], data["perturbations"]["d2"] = s["d1"], s["d2"]
        data["reference"] = s["reference"]
        return data

    def _perturbation(self, rng: np.random.Generator) -> dict:
        kinds = [k for k in PERTURBATION_KINDS if k in self.perturbations]
        kind = kinds[int(rng.integers(len(kinds)))] if len(kinds) > 1 else kinds[0]
        p = self.perturbations[kind]
        if kind == "constant":
            return {"kind": kind, "value": p["value"].draw(rng)}
        if kind == "sinusoid":
            offset = p["offset"].draw(rng)
            room = self.base.d_max - abs(offset)
            amplitude = Range(p["amplitude"].low, min(p["amplitude"].high, room)).draw(rng)
            return {"kind": kind, "offset": offset, "amplitude": amplitude, "frequency": p["frequency"].draw(rng),
                    "phase": p["phase"].draw(rng)}
        low, high = sorted((p["range"].draw(rng), p["range"].draw(rng)))
        return {"kind": kind, "low": low, "high": high, "hold": p["hold"].draw(rng),
                "seed": int(rng.integers(0, MAX_SEED + 1))}  # the plant FMU's seed parameter: an FMI Integer

    def _reference(self, rng: np.random.Generator) -> tuple[dict, dict]:
        """A reference table and the draws that made it (the table's scales: its waypoints are no columns)."""
        kinds = [k for k in REFERENCE_KINDS if k in self.reference]
        kind = kinds[int(rng.integers(len(kinds)))] if len(kinds) > 1 else kinds[0]
        r = self.reference[kind]
        if kind == "figure_eight":
            wx = r["wx"].draw(rng)
            wy = r["wy"].draw(rng) if "wy" in r else wx * r["wy_over_wx"].draw(rng)
            return {"kind": kind, "ax": r["ax"].draw(rng), "ay": r["ay"].draw(rng), "wx": wx, "wy": wy,
                    "cx": r["cx"].draw(rng), "cy": r["cy"].draw(rng)}, {}
        if kind == "table":
            scale, time_scale = r["scale"].draw(rng), r["time_scale"].draw(rng)
            return _scaled_table(r, scale, time_scale), {"scale": scale, "time_scale": time_scale}
        radius, speed = r["radius"].draw(rng), r["speed"].draw(rng)
        signs = DIRECTIONS[r["direction"]]
        sign = signs[int(rng.integers(len(signs)))] if len(signs) > 1 else signs[0]
        return {"kind": kind, "radius": radius, "omega": sign * speed / radius, "phase": r["phase"].draw(rng),
                "cx": r["cx"].draw(rng), "cy": r["cy"].draw(rng)}, {}

    def parameter_columns(self) -> list[str]:
        """The names of the sampled parameters in a row of ``cases.parquet``, in order (see ``parameters``)."""
        cols = ["x0", "y0", "theta0"]
        for d in ("d1", "d2"):
            cols += [f"{d}.kind", f"{d}.value", f"{d}.offset", f"{d}.amplitude", f"{d}.frequency", f"{d}.phase",
                     f"{d}.low", f"{d}.high", f"{d}.hold", f"{d}.seed"]
        return cols + ["reference.kind", "reference.ax", "reference.ay", "reference.wx", "reference.wy",
                       "reference.radius", "reference.omega", "reference.phase", "reference.cx", "reference.cy",
                       "reference.scale", "reference.time_scale"]

    def parameters(self, index: int) -> dict:
        """The sampled parameters of case ``index`` as one flat row (None where a kind has no such field)."""
        s = self.sample(index)
        row = dict.fromkeys(self.parameter_columns())
        row["x0"], row["y0"], row["theta0"] = s["pose"]
        for d in ("d1", "d2"):
            row.update({f"{d}.{k}": v for k, v in s[d].items()})
        row.update({f"reference.{k}": v for k, v in s["reference"].items() if f"reference.{k}" in row})
        row.update({f"reference.{k}": v for k, v in s["reference_draws"].items()})
        return row


def case_name(campaign: str, index: int) -> str:
    """The scenario name of a campaign's case (at most 40 + 11 characters, inside the scenario name rule)."""
    return f"{campaign}-case-{index:06d}" if campaign else f"case-{index:06d}"


def _reference_heading(table: dict) -> float:
    """theta_d(0) of the reference ``table`` (eq. (3): the heading of p'(0))."""
    try:
        return reference_from_dict(table).sample(0.0).theta
    except ValueError as exc:
        raise CampaignError(f"reference: {exc}") from None


def _base_scenario(value, folder: Path | None) -> Scenario:
    """The base scenario: a table, or a scenario file (relative to ``folder``) or a preset name as
    ``validation.preset_or_path`` tells them apart."""
    try:
        if isinstance(value, dict):
            return Scenario.from_dict(value)
        if not isinstance(value, str):
            raise CampaignError(f"scenario: expected a preset name, a scenario file or a table, got {show(value)}")
        found = validation.preset_or_path(value, scenario_presets(), "scenario", folder, ScenarioError)
        return Scenario.from_toml(found) if isinstance(found, Path) else Scenario.preset(found)
    except ScenarioError as exc:
        raise CampaignError(f"scenario: {exc}") from None


def _criteria(table) -> tuple[tuple[float, float], ...]:
    _table("criteria", table, ("settling",))
    rows = table.get("settling", [])
    if not isinstance(rows, list):
        raise CampaignError(f"criteria.settling: expected a list of {{ threshold = ..., by = ... }}, got {show(rows)}")
    out = []
    for i, row in enumerate(rows):
        path = f"criteria.settling[{i}]"
        _table(path, row, ("threshold", "by"))
        if set(row) != {"threshold", "by"}:
            raise CampaignError(f"{path}: needs both threshold and by")
        thr = _number(f"{path}.threshold", row["threshold"])
        if thr not in SETTLING_THRESHOLDS:
            raise CampaignError(f"{path}.threshold: must be one of the summary's settling thresholds "
                                f"{', '.join(f'{t:g}' for t in SETTLING_THRESHOLDS)}, got {exact(thr)}")
        by = validation.positive(f"{path}.by", row["by"], " [s]", CampaignError)
        out.append((thr, by))
    if len({thr for thr, _ in out}) != len(out):
        raise CampaignError("criteria.settling: each threshold at most once")
    return tuple(out)


def _initial(table, base: Scenario) -> dict:
    _table("initial", table, ("x", "y", "theta", "heading_error"))
    if ("theta" in table) == ("heading_error" in table):
        raise CampaignError("initial: give exactly one of theta (the heading) and heading_error (e1(0))")
    out = _ranges("initial", table, ("x", "y", "theta", "heading_error"), required=("x", "y"))
    out["x"].within("initial.x", *base.x_set, "the workspace")
    out["y"].within("initial.y", *base.y_set, "the workspace")
    return out


def _kind_tables(section: str, table, kinds: dict):
    """(kind, its keys, its path, a copy of its table) for each of ``kinds`` given as ``[<section>.<kind>]``, in the
    order of ``kinds``; at least one must be given."""
    _table(section, table, kinds)
    if not table:
        raise CampaignError(f"{section}: give at least one of {', '.join(kinds)}")
    for kind, keys in kinds.items():
        if kind in table:
            path = f"{section}.{kind}"
            yield kind, keys, path, dict(_table(path, table[kind], keys))


def _perturbations(table, d_max: float) -> dict:
    out = {}
    rule = f"|d_i| <= d_max = {exact(d_max)}"
    for kind, keys, path, raw in _kind_tables("perturbations", table, PERTURBATION_KINDS):
        if kind == "sinusoid":
            raw.setdefault("phase", 0.0)
        t = _ranges(path, raw, keys, required=keys)
        if kind == "constant":
            t["value"].within(f"{path}.value", -d_max, d_max, rule)
        elif kind == "sinusoid":
            t["offset"].within(f"{path}.offset", -d_max, d_max, rule)
            room = d_max - max(abs(t["offset"].low), abs(t["offset"].high))
            t["amplitude"].within(f"{path}.amplitude", 0.0, math.inf, "an amplitude")
            if t["amplitude"].low > room:
                raise CampaignError(f"{path}.amplitude: its lower end {exact(t['amplitude'].low)} exceeds d_max - "
                                    f"|offset| "
                                    f"= {exact(room)} at the ends of the offset range ({rule}); each case draws its "
                                    "amplitude up to d_max - |offset|")
            t["frequency"].within(f"{path}.frequency", 0.0, 1e3, "[rad/s]")
        else:
            t["range"].within(f"{path}.range", -d_max, d_max, rule)
            if not t["hold"].low > 0:
                raise CampaignError(f"{path}.hold: must be > 0 [s], got {exact(t['hold'].low)}")
        out[kind] = t
    return out


def _scaled_table(r: dict, scale: float, time_scale: float) -> dict:
    """The table reference of a case: the campaign's waypoints with the positions times ``scale`` and the times
    times ``time_scale`` (v_d scales by scale / time_scale, w_d by 1 / time_scale)."""
    w = r["waypoints"]
    return {"kind": "table", "t": [t * time_scale for t in w["t"]], "x": [x * scale for x in w["x"]],
            "y": [y * scale for y in w["y"]], "periodic": w["periodic"]}


def _table_kind(raw: dict, base: Scenario, folder: Path | None) -> dict:
    """``[reference.table]``: the waypoints (read from ``file`` relative to ``folder``, or inline) and the ranges of
    ``scale`` and ``time_scale`` (default 1); each corner of the two ranges must give a valid scenario (the
    workspace is hardest at the largest scale, the actuators at the largest scale and the smallest time scale, the
    stop time at the smallest time scale)."""
    path = "reference.table"
    periodic = raw.get("periodic", False)
    if not isinstance(periodic, bool):
        raise CampaignError(f"{path}.periodic: expected true or false, got {show(periodic)}")
    spec = {"kind": "table", "periodic": periodic, **{k: raw[k] for k in ("file", "t", "x", "y") if k in raw}}
    if "file" in spec and folder is None:
        raise CampaignError(f"{path}.file: a shipped campaign has no folder to read it from; give t, x, y inline")
    try:
        spec = read_waypoints(spec, folder) if "file" in spec else spec
        reference_from_dict(spec)
    except (ScenarioError, ValueError) as exc:
        raise CampaignError(f"{path}: {exc}") from None
    out = {"waypoints": {k: spec[k] for k in ("t", "x", "y", "periodic")}}
    out.update(_ranges(path, {"scale": raw.get("scale", 1.0), "time_scale": raw.get("time_scale", 1.0)},
                       ("scale", "time_scale")))
    for k in ("scale", "time_scale"):
        if not out[k].low > 0:
            raise CampaignError(f"{path}.{k}: must be > 0, got {exact(out[k].low)}")
    for scale in (out["scale"].low, out["scale"].high):
        for time_scale in (out["time_scale"].low, out["time_scale"].high):
            try:
                base.replace(reference=_scaled_table(out, scale, time_scale))
            except ScenarioError as exc:
                raise CampaignError(f"{path}: at scale = {exact(scale)}, time_scale = {exact(time_scale)}: "
                                    f"{exc}") from None
    return out


def _reference(table, base: Scenario, folder: Path | None = None) -> dict:
    half_x = min(-base.x_set[0], base.x_set[1])
    half_y = min(-base.y_set[0], base.y_set[1])
    out = {}
    for kind, keys, path, raw in _kind_tables("reference", table, REFERENCE_KINDS):
        if kind == "table":
            out[kind] = _table_kind(raw, base, folder)
            continue
        raw.setdefault("cx", 0.0)
        raw.setdefault("cy", 0.0)
        if kind == "figure_eight":
            if ("wy" in raw) == ("wy_over_wx" in raw):
                raise CampaignError(f"{path}: give exactly one of wy and wy_over_wx")
            t = _ranges(path, raw, keys, required=("ax", "ay", "wx"))
            for k in ("ax", "ay"):
                t[k].within(f"{path}.{k}", 0.0, MAX_MAGNITUDE, "an amplitude >= 0")
            if not t["wx"].low > 0:
                raise CampaignError(f"{path}.wx: must be > 0 [rad/s], got {exact(t['wx'].low)}")
            reach = {"x": t["ax"].high + max(abs(t["cx"].low), abs(t["cx"].high)),
                     "y": t["ay"].high + max(abs(t["cy"].low), abs(t["cy"].high))}
        else:
            direction = raw.pop("direction", "both")
            if direction not in DIRECTIONS:
                raise CampaignError(f"{path}.direction: must be one of {', '.join(DIRECTIONS)}, got {show(direction)}")
            raw.setdefault("phase", 0.0)
            t = _ranges(path, raw, keys, required=("radius", "speed"))
            for k in ("radius", "speed"):
                if not t[k].low > 0:
                    raise CampaignError(f"{path}.{k}: must be > 0 so that v_d > 0, got {exact(t[k].low)}")
            t["direction"] = direction
            reach = {"x": t["radius"].high + max(abs(t["cx"].low), abs(t["cx"].high)),
                     "y": t["radius"].high + max(abs(t["cy"].low), abs(t["cy"].high))}
        if not (reach["x"] < half_x and reach["y"] < half_y):
            raise CampaignError(f"{path}: the reference can reach |x_d| = {exact(reach['x'])}, |y_d| = "
                                f"{exact(reach['y'])}, which does not fit inside the workspace (|x| < {exact(half_x)}, "
                                f"|y| < {exact(half_y)})")
        out[kind] = t
    return out


# ----------------------------------------------------------------------------------------------- files
def preset_names() -> list[str]:
    """The campaigns shipped in ``orchestrator/campaigns`` (``default``)."""
    folder = resources.files(__package__).joinpath("campaigns")
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".toml"))


def load(name_or_path: str | Path) -> Campaign:
    """A campaign shipped with the package (``default``) or a campaign TOML file, as
    ``validation.preset_or_path`` tells them apart; a scenario file it names is read relative to the campaign
    file's folder."""
    found = validation.preset_or_path(name_or_path, preset_names(), "campaign", error=CampaignError)
    if isinstance(found, Path):
        return Campaign.from_dict(read(found), found.parent)
    text = resources.files(__package__).joinpath(f"campaigns/{found}.toml").read_text()
    return Campaign.from_dict(validation.parse_toml(text, f"campaign preset {found}", CampaignError))


def read(path: Path) -> dict:
    """The table of the campaign file ``path`` (``validation.read_toml``), not yet validated."""
    return validation.read_toml(path, "campaign file", CampaignError)


# ----------------------------------------------------------------------------------------------- TOML writer
# The one TOML writer of the project: the campaign folder's campaign.toml, the reproducers' scenario files, and the
# tests' scenario and campaign files.
_BARE = re.compile(r"[A-Za-z0-9_-]+")


def _key(k: str) -> str:
    return k if _BARE.fullmatch(k) else _string(k)


def _string(s: str) -> str:
    """A TOML basic string: quote, backslash and the control characters escaped (TOML 1.0, section String)."""
    out = []
    for c in s:
        if c in '"\\':
            out.append("\\" + c)
        elif c == "\n":
            out.append("\\n")
        elif c == "\t":
            out.append("\\t")
        elif ord(c) < 0x20 or ord(c) == 0x7F:
            out.append(f"\\u{ord(c):04X}")
        else:
            out.append(c)
    return '"' + "".join(out) + '"'


def toml_value(v) -> str:
    """The TOML text of one value: a boolean, string, integer, float (``nan``, ``inf`` and ``-inf`` as TOML 1.0 spells
    them), array or inline table."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return _string(v)
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_key(k)} = {toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"no TOML form for {type(v).__name__}")


def toml_text(data: dict, header: str = "") -> str:
    """``data`` as TOML: plain values first, then one ``[table]`` per nested table (dotted headers), tables inside
    tables of perturbation and reference profiles written inline; ``tomllib.loads`` gives ``data`` back."""
    lines = [f"# {line}" if line else "#" for line in header.splitlines()]

    def table(prefix: str, t: dict) -> None:
        plain = {k: v for k, v in t.items() if not _is_section(prefix, k, v)}
        if prefix and (plain or len(plain) == len(t)):  # a table of tables only needs no header of its own
            lines.append(f"\n[{prefix}]")
        lines.extend(f"{_key(k)} = {toml_value(v)}" for k, v in plain.items())
        for k, v in t.items():
            if k not in plain:
                table(f"{prefix}.{_key(k)}" if prefix else _key(k), v)

    table("", data)
    return "\n".join(lines).lstrip("\n") + "\n"


def _is_section(prefix: str, key: str, value) -> bool:
    """Nested tables become sections, except a scenario's profiles (d1, d2, reference's own fields) kept inline."""
    return isinstance(value, dict) and not (prefix.endswith("perturbations") and key in ("d1", "d2"))


