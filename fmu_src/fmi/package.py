"""The product's three FMUs (reference, controller, plant) built from one scenario, and their staleness check.

``build_all`` designs all three controller variants (the controller FMU carries every design, its ``variant``
parameter picks one, the requested variant being its start value), sets each FMU's parameter start values from
the scenario (a table reference's waypoints go into the reference FMU's resources instead: ``reference_resources``)
and writes ``build-stamp.json`` beside the FMUs: the sources' digest, the scenario, the variant,
``allow_unverified`` and the SHA-256 of each FMU file.  ``ensure_built`` rebuilds only when the stamp does not match
the current sources, scenario, variant and ``allow_unverified``, or an FMU file is not the one built (missing,
corrupt, swapped).  Beside the FMUs it writes the loop's system files (``fmu_src.systems``: ``UnicycleLoop.ssp``,
``OspSystemStructure.xml``, the container ``UnicycleLoop.fmu``), each validated (``SystemFileError`` refuses the
build); the stamp records their SHA-256 too (``system_files``), so a changed one makes the folder stale (a missing
one does not: ``run`` needs only the FMUs).

Since the ``variant`` parameter can select any of the three designs, a variant whose LMI check fails refuses the
build (``VerificationError``) whether or not it was requested, unless ``allow_unverified``; the design JSONs in the
FMU record the verdict.  The folder is written through ``fmu_src.outputs.Staged``: built beside the target and
swapped in complete; a folder holding files the tool did not write is refused, never overwritten.  A ``Stop``
request is honoured between the designs and between the FMUs (``Interrupted``; the staging folder is removed).
"""

from __future__ import annotations

import hashlib
import json
import warnings
from pathlib import Path

from fmu_src.design import VARIANTS, DesignError, design
from fmu_src.outputs import Staged, Stop
from fmu_src.scenario import Scenario
from fmu_src.systems.write import FILES as SYSTEM_FILES, write_system_files

from .build import build_fmu
from .reference import TABLE_RESOURCE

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
            if path.suffix in (".py", ".toml", ".c", ".h") and "__pycache__" not in path.parts:
                h.update(str(path.relative_to(pkg.parent)).encode())
                h.update(path.read_bytes())
    return h.hexdigest()


def fmu_digests(out_dir: str | Path) -> dict[str, str]:
    """SHA-256 of each FMU file present in ``out_dir``, {file name: hex digest}."""
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in fmu_paths(out_dir).values() if p.is_file()}


def system_digests(out_dir: str | Path) -> dict[str, str]:
    """SHA-256 of each system file (``fmu_src.systems``: SSP, OSP, container FMU) present in ``out_dir``."""
    files = [Path(out_dir) / name for name in SYSTEM_FILES]
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in files if p.is_file()}


def _stamp(scenario: Scenario, variant: str, allow_unverified: bool, fmus: dict[str, str],
           systems: dict[str, str]) -> dict:
    return {"sources": _source_digest(), "scenario": scenario.to_dict(), "variant": variant,
            "allow_unverified": allow_unverified, "fmus": fmus, "system_files": systems}


def start_values(scenario: Scenario, variant: str) -> dict[str, dict]:
    """Parameter start values of each FMU for ``scenario``."""
    plant = {"x0": scenario.pose0[0], "y0": scenario.pose0[1], "theta0": scenario.pose0[2], "d_max": scenario.d_max}
    for i, profile in ((1, scenario.d1), (2, scenario.d2)):
        spec = profile.to_dict()
        plant[f"d{i}_kind"] = spec.pop("kind")
        plant.update({f"d{i}_{k}": v for k, v in spec.items()})
    ref = dict(scenario.reference_spec)
    if ref["kind"] == "table":  # the waypoints are a resource (reference_resources), not parameters
        ref = {"kind": "table"}
    return {"UnicycleReference": ref, "UnicycleController": {"variant": variant}, "UnicyclePlant": plant}


def reference_resources(scenario: Scenario) -> dict[str, bytes]:
    """The reference FMU's own resources for ``scenario``: a table reference's waypoints (``TABLE_RESOURCE``,
    floats written exactly, so that the FMU's spline is the in-process one), nothing for the other kinds."""
    spec = scenario.reference_spec
    if spec["kind"] != "table":
        return {}
    table = {key: spec[key] for key in ("t", "x", "y", "periodic")}
    return {TABLE_RESOURCE: (json.dumps(table) + "\n").encode()}


def _design_resource(d) -> bytes:
    """The design JSON without its run-time measurements (design and LMI solve times), so that the same
    sources and scenario give the same FMU content and GUID."""
    data = d.to_dict()
    data.pop("design_time_s", None)
    data["lmi"].pop("solve_time_s", None)
    return (json.dumps(data, indent=2) + "\n").encode()


def check_variant(variant: str) -> None:
    """``DesignError`` unless ``variant`` is one of ``VARIANTS``."""
    if variant not in VARIANTS:
        raise DesignError(f"unknown variant {variant!r}; expected one of {', '.join(VARIANTS)}")


def design_variants(scenario: Scenario, variant: str, allow_unverified: bool, stop: Stop) -> dict:
    """The design of every variant, {variant: Design}, the requested ``variant`` first (so that its
    ``VerificationError`` is the one raised); ``stop`` is checked before each (both FMU kinds carry all three)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        made = {}
        for v in sorted(VARIANTS, key=lambda v: v != variant):
            stop.check("while building the FMUs")
            made[v] = design(scenario, v, allow_unverified)
    return made


def build_all(scenario: Scenario, variant: str, out_dir: str | Path, allow_unverified: bool = False,
              stop: Stop | None = None) -> list[Path]:
    """Build the three FMUs into the folder ``out_dir``, replacing it as a whole; return their paths (reference,
    controller, plant).

    Raises ``fmu_src.outputs.OutputError`` before any design if ``out_dir`` may not be written,
    ``VerificationError`` before any FMU is built if a variant's check fails (requested variant first) and not
    ``allow_unverified``, and ``fmu_src.outputs.Interrupted`` between two designs or two FMUs once ``stop`` is
    requested (``out_dir`` is then left as it was).
    """
    stop = stop or Stop()
    check_variant(variant)
    with Staged(out_dir, "FMU folder") as tmp:
        made = design_variants(scenario, variant, allow_unverified, stop)
        designs = {f"design-{v}.json": _design_resource(made[v]) for v in VARIANTS}
        starts = start_values(scenario, variant)
        scenario_json = json.dumps(scenario.to_dict(), indent=1, sort_keys=True).encode()
        names = []
        for name, script in MODELS.items():
            stop.check("while building the FMUs")
            resources = {"scenario.json": scenario_json}
            if name == "UnicycleController":
                resources.update(designs)
            if name == "UnicycleReference":
                resources.update(reference_resources(scenario))
            names.append(build_fmu(script, tmp, resources=resources, start_values=starts[name]).name)
        stop.check("while building the FMUs")
        write_system_files(tmp, scenario)  # UnicycleLoop.ssp, OspSystemStructure.xml, UnicycleLoop.fmu, validated
        stamp = _stamp(scenario, variant, allow_unverified, fmu_digests(tmp), system_digests(tmp))
        (tmp / STAMP).write_text(json.dumps(stamp, indent=1, sort_keys=True) + "\n")
    return [Path(out_dir) / n for n in names]


def fmu_paths(out_dir: str | Path) -> dict[str, Path]:
    return {name: Path(out_dir) / f"{name}.fmu" for name in MODELS}


def is_current(scenario: Scenario, variant: str, out_dir: str | Path, allow_unverified: bool = False) -> bool:
    """True when the FMUs in ``out_dir`` were built from the current sources for this scenario and variant, with
    the same ``allow_unverified``, and are the files that build wrote (their SHA-256 in the stamp)."""
    out = Path(out_dir)
    try:
        recorded = json.loads((out / STAMP).read_text())
        digests, systems = fmu_digests(out), system_digests(out)
    except (OSError, ValueError):  # no stamp, a folder that cannot be read, a stamp that is not JSON
        return False
    vouched = recorded.get("system_files") if isinstance(recorded, dict) else None
    if not isinstance(vouched, dict) or any(vouched.get(name) != d for name, d in systems.items()):
        return False  # a system file that is not the one built (``run`` needs none of them: a missing one is no cause)
    return (len(digests) == len(MODELS)
            and recorded == json.loads(json.dumps(_stamp(scenario, variant, allow_unverified, digests, vouched))))


def ensure_built(scenario: Scenario, variant: str, out_dir: str | Path, allow_unverified: bool = False,
                 stop: Stop | None = None) -> dict[str, Path]:
    """Build the FMUs (``build_all``) unless they are current; return {name: path}."""
    if not is_current(scenario, variant, out_dir, allow_unverified):
        build_all(scenario, variant, out_dir, allow_unverified=allow_unverified, stop=stop)
    return fmu_paths(out_dir)
