"""The folder of the product's three FMUs (``fmu_src.interface.MODELS``) as one build writes it, for both kinds of
FMU: its paths, the build stamp, its staleness and ``ensure_built``.  A kind (``Packaging``) supplies only how it
builds the models: the pythonfmu kind in ``fmu_src.fmi.package``, the native C kind in ``fmu_src.native.package``.

``Packaging.build`` checks the variant and the scenario (the kind's ``check_scenario``, before anything is
written), then, inside a ``fmu_src.outputs.Staged`` folder (built beside the target and swapped in complete; a
folder holding files the tool did not write is refused, never overwritten), designs all three variants (every FMU
kind carries every design, the controller's ``variant`` parameter picks one, the requested variant being its start
value; a variant whose LMI check fails refuses the build, ``VerificationError``, whether or not it was requested,
unless ``allow_unverified``), lets the kind write its files (``write_models``) and writes ``build-stamp.json``:
the kind, the sources' digest, the scenario, the variant, ``allow_unverified``, the SHA-256 of each FMU file and of
each system file written (``fmu_src.systems``).  A ``Stop`` request is honoured between the designs and between
the FMUs (``Interrupted``; the staging folder is removed).

``Packaging.is_current`` is true only when the stamp matches the current sources, scenario, variant, kind and
``allow_unverified``, every FMU file is the one built (not missing, corrupt or swapped) and every system file the
stamp records is, where present, the one built (a missing one is no cause: ``run`` needs only the FMUs; the native
kind writes none); ``ensure_built`` rebuilds otherwise.
"""

from __future__ import annotations

import hashlib
import json
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from fmu_src.design import DesignError, design
from fmu_src.interface import CONTROLLER_MODEL, MODELS, PLANT_MODEL, REFERENCE_MODEL, VARIANTS
from fmu_src.outputs import Staged, Stop
from fmu_src.scenario import Scenario
from fmu_src.systems.write import FILES as SYSTEM_FILES

STAMP = "build-stamp.json"
#: the packages whose sources go into the FMUs of either kind: fmu_src and plant_model
SOURCE_PACKAGES = (Path(__file__).resolve().parent, Path(__file__).resolve().parent.parent / "plant_model")


def source_digest() -> str:
    """SHA-256 over every source file bundled into or compiled for the FMUs (``SOURCE_PACKAGES``)."""
    h = hashlib.sha256()
    for pkg in SOURCE_PACKAGES:
        for path in sorted(pkg.rglob("*")):
            if path.suffix in (".py", ".toml", ".c", ".h") and "__pycache__" not in path.parts:
                h.update(str(path.relative_to(pkg.parent)).encode())
                h.update(path.read_bytes())
    return h.hexdigest()


def fmu_paths(out_dir: str | Path) -> dict[str, Path]:
    """{name: path} of the three FMUs in ``out_dir``."""
    return {name: Path(out_dir) / f"{name}.fmu" for name in MODELS}


def fmu_digests(out_dir: str | Path) -> dict[str, str]:
    """SHA-256 of each FMU file present in ``out_dir``, {file name: hex digest}."""
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in fmu_paths(out_dir).values() if p.is_file()}


def system_digests(out_dir: str | Path) -> dict[str, str]:
    """SHA-256 of each system file (``fmu_src.systems``: SSP, OSP, container FMU) present in ``out_dir``."""
    files = [Path(out_dir) / name for name in SYSTEM_FILES]
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in files if p.is_file()}


def start_values(scenario: Scenario, variant: str) -> dict[str, dict]:
    """Parameter start values of each FMU for ``scenario``."""
    plant = {"x0": scenario.pose0[0], "y0": scenario.pose0[1], "theta0": scenario.pose0[2], "d_max": scenario.d_max}
    for i, profile in ((1, scenario.d1), (2, scenario.d2)):
        spec = profile.to_dict()
        plant[f"d{i}_kind"] = spec.pop("kind")
        plant.update({f"d{i}_{k}": v for k, v in spec.items()})
    ref = dict(scenario.reference_spec)
    if ref["kind"] == "table":  # the waypoints are a resource of the python kind, not parameters
        ref = {"kind": "table"}
    return {REFERENCE_MODEL.name: ref, CONTROLLER_MODEL.name: {"variant": variant}, PLANT_MODEL.name: plant}


def check_variant(variant: str) -> None:
    """``DesignError`` unless ``variant`` is one of ``VARIANTS``."""
    if variant not in VARIANTS:
        raise DesignError(f"unknown variant {variant!r}; expected one of {', '.join(VARIANTS)}")


def design_variants(scenario: Scenario, variant: str, allow_unverified: bool, stop: Stop) -> dict:
    """The design of every variant, {variant: Design}, the requested ``variant`` first (so that its
    ``VerificationError`` is the one raised); ``stop`` is checked before each."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        made = {}
        for v in sorted(VARIANTS, key=lambda v: v != variant):
            stop.check("while building the FMUs")
            made[v] = design(scenario, v, allow_unverified)
    return made


def accept_any_scenario(scenario: Scenario) -> None:
    """The ``check_scenario`` of a kind that builds every scenario."""


@dataclass(frozen=True)
class Packaging:
    """One kind of FMU: its name (``orchestrator.FMU_KINDS``), how it writes the three FMUs and what it refuses.

    ``write_models(scenario, variant, designs, folder, stop)`` writes the FMUs of ``MODELS`` (and whatever else the
    kind ships, such as the system files) into the staging ``folder``, checking ``stop`` between two FMUs;
    ``designs`` is {variant: Design} of every variant.  ``check_scenario(scenario)`` raises
    ``fmu_src.scenario.ScenarioError`` for a scenario the kind cannot carry."""

    kind: str
    write_models: Callable[[Scenario, str, dict, Path, Stop], None]
    check_scenario: Callable[[Scenario], None] = accept_any_scenario

    def stamp(self, scenario: Scenario, variant: str, allow_unverified: bool, fmus: dict[str, str],
              systems: dict[str, str]) -> dict:
        """The build stamp of a folder holding the FMU files ``fmus`` and system files ``systems`` (digests)."""
        return {"kind": self.kind, "sources": source_digest(), "scenario": scenario.to_dict(), "variant": variant,
                "allow_unverified": allow_unverified, "fmus": fmus, "system_files": systems}

    def build(self, scenario: Scenario, variant: str, out_dir: str | Path, allow_unverified: bool = False,
              stop: Stop | None = None) -> list[Path]:
        """Build the three FMUs into the folder ``out_dir``, replacing it as a whole; return their paths
        (reference, controller, plant).

        Raises ``DesignError`` for an unknown variant and the kind's ``ScenarioError`` before anything is written,
        ``fmu_src.outputs.OutputError`` before any design if ``out_dir`` may not be written, ``VerificationError``
        before any FMU is built if a variant's check fails (requested variant first) and not ``allow_unverified``,
        whatever the kind's ``write_models`` raises, and ``fmu_src.outputs.Interrupted`` between two designs or two
        FMUs once ``stop`` is requested (``out_dir`` is then left as it was).
        """
        stop = stop or Stop()
        check_variant(variant)
        self.check_scenario(scenario)
        with Staged(out_dir, "FMU folder") as tmp:
            designs = design_variants(scenario, variant, allow_unverified, stop)
            self.write_models(scenario, variant, designs, tmp, stop)
            stop.check("while building the FMUs")
            stamp = self.stamp(scenario, variant, allow_unverified, fmu_digests(tmp), system_digests(tmp))
            (tmp / STAMP).write_text(json.dumps(stamp, indent=1, sort_keys=True) + "\n")
        return list(fmu_paths(out_dir).values())

    def is_current(self, scenario: Scenario, variant: str, out_dir: str | Path,
                   allow_unverified: bool = False) -> bool:
        """True when ``out_dir`` holds FMUs of this kind built from the current sources for this scenario and
        variant, with the same ``allow_unverified``, and they (and the system files the stamp records, where
        present) are the files the build wrote (their SHA-256 in the stamp)."""
        out = Path(out_dir)
        try:
            recorded = json.loads((out / STAMP).read_text())
            digests, systems = fmu_digests(out), system_digests(out)
        except (OSError, ValueError):  # no stamp, a folder that cannot be read, a stamp that is not JSON
            return False
        vouched = recorded.get("system_files") if isinstance(recorded, dict) else None
        if not isinstance(vouched, dict) or any(name in vouched and vouched[name] != d for name, d in systems.items()):
            return False  # a system file that is not the one built (``run`` needs none: a missing one is no cause)
        return (len(digests) == len(MODELS) and recorded
                == json.loads(json.dumps(self.stamp(scenario, variant, allow_unverified, digests, vouched))))

    def ensure_built(self, scenario: Scenario, variant: str, out_dir: str | Path, allow_unverified: bool = False,
                     stop: Stop | None = None) -> dict[str, Path]:
        """Build the FMUs (``build``) unless they are current; return {name: path}."""
        if not self.is_current(scenario, variant, out_dir, allow_unverified):
            self.build(scenario, variant, out_dir, allow_unverified=allow_unverified, stop=stop)
        return fmu_paths(out_dir)
