"""Long fuzz campaign on the C API of the three product FMUs (the CI runs a bounded one: tests/test_fmi_fuzz.py).

Builds the FMUs of the paper scenario into a temporary folder, runs ``--sequences`` random FMI call sequences per
FMU (see tests/fmi_fuzz.py) in child processes, two FMUs at a time, and prints one JSON document: per FMU the
sequences and calls made, the statuses returned, the wall time, every problem and every crash (with the sequence
that causes it, replayed alone).  Exit status 1 if any problem or crash was found.

    python benchmarks/fuzz_fmus.py --sequences 5000 --seed 7
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import warnings
import zipfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))

import fmi_fuzz  # noqa: E402

from fmu_src.fmi.package import build_all  # noqa: E402
from fmu_src.scenario import Scenario  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sequences", type=int, default=2000, help="sequences per FMU (default 2000)")
    ap.add_argument("--length", type=int, default=30, help="random calls per sequence (default 30)")
    ap.add_argument("--seed", type=int, default=1, help="campaign seed (default 1)")
    ap.add_argument("--batch", type=int, default=200, help="sequences per child process (default 200)")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="unicycle-fuzz-") as tmp:
        tmp = Path(tmp)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            paths = build_all(Scenario.preset("paper"), "corrected", tmp / "fmus")
        folders = {}
        for path in paths:
            folder = tmp / path.stem
            with zipfile.ZipFile(path) as zf:
                zf.extractall(folder)
            for so in (folder / "binaries" / "linux64").glob("*.so"):
                so.chmod(0o755)
            folders[path.stem] = folder

        def one(item):
            name, folder = item
            calls = fmi_fuzz.sequences(fmi_fuzz.model_info(folder), args.sequences, args.seed, args.length)
            return name, fmi_fuzz.run_batches(folder, calls, batch=args.batch)

        with ThreadPoolExecutor(max_workers=2) as pool:
            report = dict(pool.map(one, sorted(folders.items())))
    report = {"seed": args.seed, "sequences_per_fmu": args.sequences, "length": args.length, "fmus": report}
    print(json.dumps(report, indent=1))
    return int(any(r["problems"] or r["crashes"] for r in report["fmus"].values()))


if __name__ == "__main__":
    sys.exit(main())
