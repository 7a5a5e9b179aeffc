"""What the benchmarks report about the machine they ran on, so that figures are read with their context."""
from __future__ import annotations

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
