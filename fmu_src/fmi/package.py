"""The product's three FMUs (reference, controller, plant) built from one scenario, and their staleness check.

``build_all`` designs all three controller variants (the controller FMU carries every design, its ``variant``
parameter picks one, the requested variant being its start value), sets each FMU's parameter start values from
the scenario and writes ``build-stamp.json`` beside the FMUs.  ``ensure_built`` rebuilds only when the stamp does
not match the current sources, scenario and variant.
"""

from __future__ import annotations

import hashlib
import json
import warnings
from pathlib import Path

from fmu_src.design import VARIANTS, design
from fmu_src.scenario import Scenario

from .build import build_fmu

HERE = Path(__file__).resolve().parent
#: FMU name -> wrapper script
MODELS = {
    "UnicycleReference": HERE / "reference.py",
    "UnicycleController": HERE / "controller.py",
    "UnicyclePlant": HERE / "plant.py",
}
STAMP = "build-stamp.json"


def _source_digest() -> str:
    """SHA-256 over every source file bundled into the FMUs (fmu_src and plant_model)."""
    h = hashlib.sha256()
    for pkg in (HERE.parent, HERE.parent.parent / "plant_model"):
        for path in sorted(pkg.rglob("*")):
            if path.suffix in (".py", ".toml", ".c") and "__pycache__" not in path.parts:
                h.update(str(path.relative_to(pkg.parent)).encode())
                h.update(path.read_bytes())
    return h.hexdigest()


def _stamp(scenario: Scenario, variant: str) -> dict:
    return {"sources": _source_digest(), "scenario": scenario.to_dict(), "variant": variant}


def start_values(scenario: Scenario, variant: str) -> dict[str, dict]:
    """Parameter start values of each FMU for ``scenario``."""
    plant = {"x0": scenario.pose0[0], "y0": scenario.pose0[1], "theta0": scenario.pose0[2], "d_max": scenario.d_max}
    for i, profile in ((1, scenario.d1), (2, scenario.d2)):
        spec = profile.to_dict()
        plant[f"d{i}_kind"] = spec.pop("kind")
        plant.update({f"d{i}_{k}": v for k, v in spec.items()})
    ref = dict(scenario.reference_spec)
    return {"UnicycleReference": ref, "UnicycleController": {"variant": variant}, "UnicyclePlant": plant}


def _design_resource(d) -> bytes:
    """The design JSON without its run-time measurements (design and LMI solve times), so that the same
    sources and scenario give the same FMU content and GUID."""
    data = d.to_dict()
    data.pop("design_time_s", None)
    data["lmi"].pop("solve_time_s", None)
    return (json.dumps(data, indent=2) + "\n").encode()


def build_all(scenario: Scenario, variant: str, out_dir: str | Path, progress=None) -> list[Path]:
    """Build the three FMUs into ``out_dir``; return their paths (reference, controller, plant)."""
    if variant not in VARIANTS:
        raise ValueError(f"unknown variant {variant!r}; expected one of {', '.join(VARIANTS)}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / STAMP).unlink(missing_ok=True)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        designs = {f"design-{v}.json": _design_resource(design(scenario, v)) for v in VARIANTS}
    starts = start_values(scenario, variant)
    scenario_json = json.dumps(scenario.to_dict(), indent=1, sort_keys=True).encode()
    paths = []
    for k, (name, script) in enumerate(MODELS.items()):
        resources = {"scenario.json": scenario_json}
        if name == "UnicycleController":
            resources.update(designs)
        paths.append(build_fmu(script, out, resources=resources, start_values=starts[name]))
        if progress is not None:
            progress(k + 1, len(MODELS))
    (out / STAMP).write_text(json.dumps(_stamp(scenario, variant), indent=1, sort_keys=True) + "\n")
    return paths


def fmu_paths(out_dir: str | Path) -> dict[str, Path]:
    return {name: Path(out_dir) / f"{name}.fmu" for name in MODELS}


def is_current(scenario: Scenario, variant: str, out_dir: str | Path) -> bool:
    """True when the FMUs in ``out_dir`` were built from the current sources for this scenario and variant."""
    out = Path(out_dir)
    stamp = out / STAMP
    if not stamp.is_file() or not all(p.is_file() for p in fmu_paths(out).values()):
        return False
    try:
        recorded = json.loads(stamp.read_text())
    except json.JSONDecodeError:
        return False
    return recorded == json.loads(json.dumps(_stamp(scenario, variant)))


def ensure_built(scenario: Scenario, variant: str, out_dir: str | Path, progress=None) -> dict[str, Path]:
    """Build the FMUs unless they are current; return {name: path}."""
    if not is_current(scenario, variant, out_dir):
        build_all(scenario, variant, out_dir, progress=progress)
    return fmu_paths(out_dir)
