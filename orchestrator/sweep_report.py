"""What a campaign leaves in its folder: the table of cases, ``campaign.json``, the reproducers and the plots.

``cases.parquet`` (``cases.csv`` when pyarrow is not installed) holds one row per case and variant: the case index,
the campaign seed, the outcome, every sampled parameter (``Campaign.parameters``), every figure of the case's
``summary.json`` flattened to dotted names (``constraints.x.max_violation``), and the case's attempts, error,
traceback, wall time and worker.  Outcomes: ``violated`` (a constraint of x, y, v, omega broken at some step, or a
signal not finite), ``not settled`` (every constraint held but ||e|| of eq. (2) did not stay below a threshold of
the campaign's criteria from its time on; without criteria, did not settle below 0.05 by the stop time), ``error``
(the case raised or timed out twice), ``ok`` otherwise.

Rates come with 95 % Wilson score intervals (E. B. Wilson, JASA 22 (1927) 209-212): for k successes in n,
(p + z^2/2n +- z sqrt(p(1-p)/n + z^2/4n^2)) / (1 + z^2/n), p = k/n, z = 1.959964.
"""

from __future__ import annotations

import csv
import json
import math
import re
from pathlib import Path

import numpy as np

from fmu_src.outputs import TOOL, Staged

from .campaign import Campaign, toml_text
from .summary import SETTLING_THRESHOLDS

OUTCOMES = ("ok", "violated", "not settled", "error")
#: the columns that hold wall-clock measurements or where a case ran: they differ from run to run
VOLATILE_COLUMNS = ("wall_time_s", "mpc.solve_time_median_s", "mpc.solve_time_p95_s", "mpc.solve_time_max_s",
                    "case_wall_s", "worker")
#: summary fields not repeated in the table (the case's scenario name; its variant and engine have their columns)
_SKIPPED = {"scenario", "variant", "tracking.verdict"}
_Z95 = 1.959963984540054
#: the campaign's report document
DOCUMENT_FILE = "campaign.json"
#: the figures whose percentiles over the cases campaign.json gives
PERCENTILE_FIGURES = ("tracking.settling_time_0.05", "tracking.settling_time_0.01", "tracking.final_error_norm",
                      "tracking.max_error_norm_last_10s", "mpc.solve_time_median_s", "mpc.solve_time_max_s",
                      "wall_time_s", "case_wall_s")
PERCENTILES = (50, 90, 95, 99, 100)
#: how many worst cases campaign.json lists
WORST = 10
TABLE_NAMES = {"parquet": "cases.parquet", "csv": "cases.csv"}


# ----------------------------------------------------------------------------------------------- outcomes
def flatten(summary: dict, prefix: str = "") -> dict:
    """A ``summary.json`` document as one flat row of dotted names (``constraints.x.max_violation``)."""
    row = {}
    for key, value in summary.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            row.update(flatten(value, f"{name}."))
        elif name not in _SKIPPED:
            row[name] = value
    return row


def outcome(summary: dict | None, criteria, stop_time: float) -> str:
    """The outcome of a case from its summary (None when it errored); see the module docstring.

    A criterion (threshold, by) holds when ||e|| stayed below the threshold from min(by, stop_time) on, i.e. the
    summary's ``settling_time_<threshold>`` is not None and at most that time.
    """
    if summary is None:
        return "error"
    if not (summary["constraints"]["satisfied"] and summary["finite"]):
        return "violated"
    tr = summary["tracking"]
    if not criteria:
        return "ok" if tr["tracked"] else "not settled"
    for thr, by in criteria:
        at = tr[f"settling_time_{thr:g}"]
        if at is None or at > min(by, stop_time):
            return "not settled"
    return "ok"


def case_row(campaign: Campaign, result: dict) -> dict:
    """The table row of a finished case: ``result`` is what ``sweep.run_batch`` returned for it."""
    summary = result.get("summary")
    row = {"case": result["case"], "variant": result["variant"], "seed": campaign.seed,
           "engine": campaign.engine, "outcome": outcome(summary, campaign.criteria, campaign.stop_time)}
    row.update(campaign.parameters(result["case"]))
    if summary is not None:
        row.update(flatten(summary))
    row.update({"attempts": result["attempts"], "error": result.get("error"), "traceback": result.get("traceback"),
                "case_wall_s": result["case_wall_s"], "worker": result["worker"]})
    return row


def counts(rows) -> dict:
    """The number of rows of each outcome, and the total."""
    out = {k: 0 for k in OUTCOMES}
    for r in rows:
        out[r["outcome"]] += 1
    return {"total": sum(out.values()), **out}


def wilson(k: int, n: int, z: float = _Z95) -> tuple[float, float]:
    """The Wilson score interval of k successes in n trials (module docstring); (0, 1) when n = 0."""
    if n == 0:
        return (0.0, 1.0)
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return (max(0.0, centre - half), min(1.0, centre + half))


def _rate(k: int, n: int) -> dict:
    lo, hi = wilson(k, n)
    return {"k": k, "n": n, "rate": k / n if n else None, "ci95": [lo, hi]}


def statistics(campaign: Campaign, rows: list[dict]) -> dict:
    """Counts, rates with 95 % Wilson intervals (over the cases that ran, errors apart), percentiles, MPC failures."""
    ran = [r for r in rows if r["outcome"] != "error"]
    n = len(ran)
    rates = {
        "constraints_held": _rate(sum(bool(r["constraints.satisfied"]) and bool(r["finite"]) for r in ran), n),
        "tracked": _rate(sum(bool(r["tracking.tracked"]) for r in ran), n),
    }
    for thr, by in campaign.criteria:
        at = min(by, campaign.stop_time)
        key = f"tracking.settling_time_{thr:g}"
        rates[f"settled_{thr:g}_by_{at:g}s"] = _rate(sum(r[key] is not None and r[key] <= at for r in ran), n)
    rates["mpc_failure_free"] = _rate(sum(r["mpc.failures"] == 0 for r in ran), n)
    rates["ok"] = _rate(sum(r["outcome"] == "ok" for r in ran), n)
    rates["error"] = _rate(len(rows) - n, len(rows))
    percentiles = {}
    for fig in PERCENTILE_FIGURES:
        values = np.array([r[fig] for r in rows if r.get(fig) is not None], dtype=float)
        percentiles[fig] = {"n": int(values.size),
                            **{f"p{q}" if q < 100 else "max": (float(np.percentile(values, q)) if values.size else None)
                               for q in PERCENTILES}}
    return {
        "counts": counts(rows),
        "by_variant": {v: counts([r for r in rows if r["variant"] == v]) for v in campaign.variants},
        "rates": rates,
        "percentiles": percentiles,
        "mpc": {"failures": int(sum(r["mpc.failures"] for r in ran)),
                "cases_with_failures": int(sum(r["mpc.failures"] > 0 for r in ran)),
                "calls": int(sum(r["mpc.calls"] for r in ran))},
    }


def _excess(r: dict) -> float:
    """The largest constraint excess of a row, relative to the half-width of its set."""
    worst = 0.0
    for k in ("x", "y", "v", "omega"):
        width = 0.5 * (r[f"constraints.{k}.upper"] - r[f"constraints.{k}.lower"])
        worst = max(worst, r[f"constraints.{k}.max_violation"] / width)
    return worst


def worst_rows(rows: list[dict], count: int = WORST) -> list[dict]:
    """The worst cases first: errors, then violations by their largest relative excess, then cases not settled,
    then the rest, each by its final error norm (and index, for a fixed order)."""
    rank = {"error": 0, "violated": 1, "not settled": 2, "ok": 3}

    def key(r):
        if r["outcome"] == "error":
            return (0, 0.0, 0.0, r["case"], r["variant"])
        settle = r["tracking.settling_time_0.05"]
        return (rank[r["outcome"]], -_excess(r), -(math.inf if settle is None else settle),
                -r["tracking.final_error_norm"], r["case"], r["variant"])

    return sorted(rows, key=key)[:count]


def reproducer_name(row: dict) -> str:
    return f"case-{row['case']:06d}-{row['variant']}.toml"


def run_command(row: dict, path: str) -> str:
    """The command that reruns a case alone from its reproducer."""
    engine = " --in-process" if row["engine"] == "in-process" else ""
    return f"unicycle-cosim run --scenario {path} --variant {row['variant']}{engine}"


def _short(row: dict) -> dict:
    keep = ("case", "variant", "outcome", "x0", "y0", "theta0", "d1.kind", "d2.kind", "reference.kind",
            "constraints.satisfied", "tracking.final_error_norm", "tracking.settling_time_0.05",
            "tracking.settling_time_0.01", "mpc.failures", "error")
    return {k: row.get(k) for k in keep}


# ----------------------------------------------------------------------------------------------- the table
def table_format() -> str:
    """``parquet`` when pyarrow can be imported, else ``csv``."""
    try:
        import pyarrow.parquet  # noqa: F401
    except ImportError:
        return "csv"
    return "parquet"


def _columns(rows: list[dict]) -> list[str]:
    cols: dict[str, None] = {}
    for r in rows:
        cols.update(dict.fromkeys(r))
    return list(cols)


def write_table(rows: list[dict], path: Path, fmt: str) -> None:
    """Write ``rows`` (dicts; missing keys are empty) as Parquet or CSV, columns in order of first appearance.

    Column types: bool, int64, float64 (ints among floats become floats) or string; CSV cells are ``repr`` of
    floats (exact), ``true``/``false``, integers, text, empty for None."""
    cols = _columns(rows)
    columns = {}
    for c in cols:
        values = [r.get(c) for r in rows]
        kind = _kind(values)
        if kind == "float":
            values = [None if v is None else float(v) for v in values]
        elif kind == "str":
            values = [None if v is None else str(v) for v in values]
        columns[c] = (kind, values)
    if fmt == "parquet":
        import pyarrow as pa
        import pyarrow.parquet as pq

        types = {"bool": pa.bool_(), "int": pa.int64(), "float": pa.float64(), "str": pa.string()}
        schema = pa.schema([pa.field(c, types[kind]) for c, (kind, _) in columns.items()])
        arrays = [pa.array(values, type=types[kind]) for kind, values in columns.values()]
        pq.write_table(pa.Table.from_arrays(arrays, schema=schema), path)
        return
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(cols)
        w.writerows(zip(*[[_cell(v) for v in values] for _, values in columns.values()]))


def _kind(values) -> str:
    present = [v for v in values if v is not None]
    if present and all(isinstance(v, bool) for v in present):
        return "bool"
    if present and all(isinstance(v, int) and not isinstance(v, bool) for v in present):
        return "int"
    if present and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in present):
        return "float"
    return "str"


def _cell(v) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)
    return str(v)


_INT = re.compile(r"-?\d+")
#: the text columns of the table (and every ``*.kind``): a CSV cell of theirs is text even if it looks like a number
TEXT_COLUMNS = {"variant", "engine", "outcome", "error", "traceback", "worker", "master"}


def _parse(column: str, cell: str):
    if cell == "":
        return None
    if column in TEXT_COLUMNS or column.endswith(".kind"):
        return cell
    if cell in ("true", "false"):
        return cell == "true"
    if _INT.fullmatch(cell):
        return int(cell)
    try:
        return float(cell)
    except ValueError:
        return cell


def read_table(path: Path) -> list[dict]:
    """The rows of a table written by ``write_table`` (format from the suffix), as dicts of every column (None in
    an empty cell)."""
    path = Path(path)
    if path.suffix == ".parquet":
        import pyarrow.parquet as pq

        rows = pq.read_table(path).to_pylist()
    else:
        with open(path, newline="") as fh:
            reader = csv.reader(fh)
            cols = next(reader)
            rows = [dict(zip(cols, map(_parse, cols, cells))) for cells in reader]
    return rows


def write_file(folder: Path, name: str, write) -> None:
    """Replace ``folder/name`` by what ``write(path)`` writes, through ``Staged``: the new file is renamed over the
    old one when complete, so the folder always holds a whole file (``folder`` is the tool's)."""
    with Staged(folder / name, name, file=True, force=True) as tmp:
        write(tmp)


# ----------------------------------------------------------------------------------------------- the report
def reproducer_text(campaign: Campaign, row: dict, shown: str) -> str:
    """A scenario TOML that reruns ``row``'s case alone (``unicycle-cosim run --scenario``); ``shown`` is the path
    of the file as the command in its header names it."""
    def since(thr):
        at = row[f"tracking.settling_time_{thr:g}"]
        return "never" if at is None else f"from {at:g} s"

    what = row.get("error") or (f"outcome {row['outcome']}: constraints satisfied {row['constraints.satisfied']}, "
                                f"final error norm {row['tracking.final_error_norm']:.6g}, below 0.05 "
                                f"{since(0.05)}, below 0.01 {since(0.01)}")
    header = (f"Case {row['case']} of campaign {campaign.name} (seed {campaign.seed}), variant {row['variant']}, "
              f"engine {row['engine']}.\n{what}\nRerun it alone: {run_command(row, shown)}")
    return toml_text(campaign.scenario_dict(row["case"]), header=header)


def write_reproducers(folder: Path, campaign: Campaign, rows: list[dict]) -> dict[tuple, str]:
    """The folder ``reproducers/`` with a scenario TOML for every case that is not ``ok``, replaced as a whole;
    returns (case, variant) -> its path (``folder`` as given / reproducers / name)."""
    paths = {}
    with Staged(folder / "reproducers", "reproducers folder") as tmp:
        for r in rows:
            if r["outcome"] != "ok":
                shown = str(Path(folder) / "reproducers" / reproducer_name(r))
                (tmp / reproducer_name(r)).write_text(reproducer_text(campaign, r, shown))
                paths[(r["case"], r["variant"])] = shown
    return paths


def campaign_document(campaign: Campaign, rows: list[dict], run: dict, reproducers: dict) -> dict:
    """The ``campaign.json`` document: the campaign, how it ran, statistics and the worst cases."""
    doc = {"written_by": TOOL, "campaign": {k: v for k, v in campaign.to_dict().items() if k != "scenario"},
           "base_scenario": campaign.base.name, "run": run, **statistics(campaign, rows)}
    worst = []
    for r in worst_rows(rows):
        entry = _short(r)
        entry["reproducer"] = reproducers.get((r["case"], r["variant"]))
        if entry["reproducer"]:
            entry["command"] = run_command(r, entry["reproducer"])
        worst.append(entry)
    doc["worst_cases"] = worst
    return doc


def text_report(doc: dict) -> str:
    """A few lines for the terminal: counts, rates with their intervals, the worst cases and their reproducers."""
    c = doc["counts"]
    lines = [f"{c['total']} cases: {c['ok']} ok, {c['violated']} violated, {c['not settled']} not settled, "
             f"{c['error']} errors"]
    for name, r in doc["rates"].items():
        if r["n"]:
            lines.append(f"  {name}: {r['k']}/{r['n']} = {100 * r['rate']:.1f} % "
                         f"(95 % CI {100 * r['ci95'][0]:.1f}-{100 * r['ci95'][1]:.1f} %)")
    lines.append(f"  MPC failures: {doc['mpc']['failures']} in {doc['mpc']['cases_with_failures']} cases")
    bad = [w for w in doc["worst_cases"] if w["outcome"] != "ok"]
    for w in bad[:5]:
        lines.append(f"  worst: case {w['case']} ({w['variant']}) {w['outcome']}: {w['command']}")
    return "\n".join(lines)


# ----------------------------------------------------------------------------------------------- plots
_COLOURS = {"ok": "tab:green", "violated": "tab:red", "not settled": "tab:orange", "error": "k"}


def histogram_figure(rows: list[dict], title: str, stop_time: float):
    """Histograms of the settling times (settled cases, on [0, ``stop_time``], where every settling time lies) and
    of the final error norm (every case that ran); counts are whole numbers, so are the ticks of their axis, and a
    histogram with nothing in it says so."""
    from matplotlib.figure import Figure
    from matplotlib.ticker import MaxNLocator

    fig = Figure(figsize=(12, 4), layout="constrained")
    axes = fig.subplots(1, 3)
    ran = [r for r in rows if r["outcome"] != "error"]
    for ax, thr in zip(axes, SETTLING_THRESHOLDS):
        values = [r[f"tracking.settling_time_{thr:g}"] for r in ran if r[f"tracking.settling_time_{thr:g}"] is not None]
        ax.hist(values, bins=30, range=(0.0, stop_time), color="tab:blue")
        ax.set(xlim=(0.0, stop_time), xlabel=f"settling time below {thr:g} [s]", ylabel="cases",
               title=f"{len(values)} of {len(ran)} settled below {thr:g}")
        if not values:
            ax.text(0.5, 0.5, f"no case settled below {thr:g}", transform=ax.transAxes, ha="center", va="center")
    err = np.array([r["tracking.final_error_norm"] for r in ran], dtype=float)
    ax = axes[2]
    if err.size:
        ax.hist(np.log10(np.maximum(err, 1e-16)), bins=30, color="tab:purple")
    else:
        ax.text(0.5, 0.5, "no case ran", transform=ax.transAxes, ha="center", va="center")
    ax.set(xlabel=r"$\log_{10}$ final error norm $\|e\|$", ylabel="cases", title="final error norm")
    for ax in axes:
        ax.yaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_ylim(0, max(1.0, ax.get_ylim()[1]))
    fig.suptitle(f"Campaign {title}")
    return fig


def start_pose_figure(rows: list[dict], campaign: Campaign, title: str):
    """Start poses on the workspace, an arrow for the heading, coloured by outcome."""
    from matplotlib.figure import Figure
    from matplotlib.patches import Rectangle

    fig = Figure(figsize=(7.5, 6), layout="constrained")
    ax = fig.subplots()
    (xl, xh), (yl, yh) = campaign.base.x_set, campaign.base.y_set
    ax.add_patch(Rectangle((xl, yl), xh - xl, yh - yl, fill=False, ls="--", color="k", lw=1, label="workspace"))
    for name in OUTCOMES:
        sel = [r for r in rows if r["outcome"] == name]
        if not sel:
            continue
        x, y, th = (np.array([r[k] for r in sel]) for k in ("x0", "y0", "theta0"))
        ax.quiver(x, y, np.cos(th), np.sin(th), color=_COLOURS[name], angles="xy", scale=30, width=0.003,
                  label=f"{name} ({len(sel)})")
    pad = 0.1 * (xh - xl)
    ax.set(xlim=(xl - pad, xh + pad), ylim=(yl - pad, yh + pad), aspect="equal", xlabel="x0 [m]", ylabel="y0 [m]",
           title=f"Start poses by outcome - {title}")
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    return fig


def write_plots(folder: Path, campaign: Campaign, rows: list[dict], worst: tuple | None) -> list[str]:
    """``histograms.png``, ``start_poses.png`` and, when ``worst`` = (row, signals, scenario) is given, the worst
    case's trajectory and error norm (``worst_case_trajectory.png``, ``worst_case_error_norm.png``)."""
    from .plots import figures

    title = f"{campaign.name} ({', '.join(campaign.variants)}, {campaign.engine})"
    written = []
    for name, fig in (("histograms.png", histogram_figure(rows, title, campaign.stop_time)),
                      ("start_poses.png", start_pose_figure(rows, campaign, title))):
        write_file(folder, name, lambda p, fig=fig: fig.savefig(p, dpi=100, format="png"))
        written.append(name)
    if worst is not None:
        row, signals, scenario = worst
        label = f"worst case {row['case']} of campaign {campaign.name} ({row['outcome']}, {row['variant']})"
        traj, _, err = figures(signals, scenario, label)
        for name, fig in (("worst_case_trajectory.png", traj), ("worst_case_error_norm.png", err)):
            write_file(folder, name, lambda p, fig=fig: fig.savefig(p, dpi=100, format="png"))
            written.append(name)
    return written


def write_document(folder: Path, doc: dict) -> None:
    write_file(folder, DOCUMENT_FILE, lambda p: Path(p).write_text(json.dumps(doc, indent=2) + "\n"))
