"""The system files ``build_all`` writes beside the three FMUs: ``UnicycleLoop.ssp``, ``OspSystemStructure.xml``
and ``UnicycleLoop.fmu`` (each validated as it is written; ``SystemFileError`` refuses the build)."""

from __future__ import annotations

from pathlib import Path

from . import container, osp, ssp

#: the system files, in the order they are written
FILES = (ssp.FILE, osp.FILE, container.FILE)


def write_system_files(fmu_dir: str | Path, scenario) -> list[Path]:
    """Write and validate the SSP package, the OSP system structure and the container FMU of the FMUs in
    ``fmu_dir`` (the staging folder of a build) for ``scenario``; return their paths."""
    return [ssp.write_ssp(fmu_dir, scenario), osp.write_osp(fmu_dir, scenario),
            container.write_container(fmu_dir, scenario.step_size)]
