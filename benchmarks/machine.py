"""What the benchmarks report about the machine they ran on, so that figures are read with their context."""
from __future__ import annotations

import json
import os


def machine() -> dict:
    """The CPU model (first ``model name`` of /proc/cpuinfo), the number of cores and the load average now."""
    cpu = None
    try:
        with open("/proc/cpuinfo") as fh:
            cpu = next((line.split(":", 1)[1].strip() for line in fh if line.startswith("model name")), None)
    except OSError:
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "load_average_1_5_15": [round(x, 2) for x in os.getloadavg()]}


def publish(report: dict, before: dict, json_path: str | None = None) -> None:
    """Add the machine (CPU, cores, load average ``before`` the run and now) to ``report``, print it as JSON and, if
    ``json_path``, write it there too."""
    after = machine()
    report["machine"] = {"cpu": before["cpu"], "cores": before["cores"],
                         "load_average_before": before["load_average_1_5_15"],
                         "load_average_after": after["load_average_1_5_15"]}
    print(json.dumps(report, indent=2))
    if json_path:
        with open(json_path, "w") as fh:
            json.dump(report, fh, indent=2)
