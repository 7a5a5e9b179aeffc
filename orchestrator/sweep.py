"""Robustness campaigns on Dask distributed: every case of a ``Campaign`` run with ``orchestrator.run``.

Without a scheduler address the campaign runs on a ``LocalCluster`` of K worker processes with one thread each
(the FMUs and the law are Python code holding the GIL: processes, not threads); with one (``tcp://host:8786``) the
same tasks go to that cluster, whose workers need this package installed.

* Cases are batched per task, so a worker process keeps its imports (casadi, cvxpy, fmpy) from batch to batch.
  The controller FMU carries the design of its scenario, so the ``fmpy`` engine builds each case's FMUs on the
  worker, in a scratch folder of the batch.
* A case that raises or runs longer than ``case_timeout`` (a ``Stop`` requested by a timer, honoured at the next
  simulation step) is retried once; if it fails again it is recorded as an error with its traceback.
* A worker that dies is replaced (its nanny restarts it) and the scheduler gives its batch to another worker; a
  batch that keeps killing workers (``KilledWorker``) is split into single cases, and a single case that does is
  recorded as an error.
* The table of cases is rewritten (whole, through ``Staged``) after every batch, so an interrupted or killed
  campaign keeps every finished batch, and ``resume`` runs only the cases it lacks.
* A ``Stop`` request (SIGINT, SIGTERM on the command line) cancels the batches not finished and raises
  ``Interrupted``; the finished ones stay in the table.  A request that comes while the local cluster starts is
  kept (SIGINT is held, not ignored, meanwhile) and honoured once it is up, before any case runs; the local workers
  never see the terminal's Ctrl-C, and Dask's own log lines are silenced (the sweep reports every case itself).

The campaign folder (``results/campaign-<name>`` by default) follows the rules of ``fmu_src.outputs``: it is
created through ``Staged`` (marker file, refused if it holds files the tool did not write), and every file in it is
replaced by a rename when complete.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import os
import re
import signal
import tempfile
import threading
import time
import traceback
import warnings
from dataclasses import dataclass
from pathlib import Path

from fmu_src.outputs import HOST, Interrupted, OutputError, Staged, Stop, owns_folder, scratch

from .campaign import Campaign, CampaignError, read, toml_text
from . import sweep_report as report

#: most cases in one task: larger batches cost less scheduling, smaller ones lose less to a kill and show progress
MAX_BATCH = 10
#: seconds to wait for a scheduler given by address
CONNECT_TIMEOUT = 20.0
#: most local worker processes
MAX_WORKERS = 256
CAMPAIGN_FILE = "campaign.toml"


# ----------------------------------------------------------------------------------------------- on the workers
def run_batch(tasks: list[dict]) -> list[dict]:
    """Run the cases ``tasks`` on a worker, one after the other; returns one result per task.

    A task is plain data: ``case``, ``variant``, ``engine``, ``scenario`` (the TOML layout of the case's
    scenario) and ``timeout`` [s].  A result has ``case``, ``variant``, ``summary`` (None after two failures, with
    ``error`` and ``traceback``), ``attempts``, ``case_wall_s`` and ``worker``.
    """
    with contextlib.ExitStack() as stack:
        work = None
        if any(t["engine"] == "fmpy" for t in tasks):
            work = stack.enter_context(scratch(Path(tempfile.gettempdir()) / "unicycle-cosim-sweep"))
        return [_run_case(t, work) for t in tasks]


def _run_case(task: dict, work: Path | None) -> dict:
    """One case, retried once if it raises or times out."""
    from fmu_src.scenario import Scenario

    from .api import run

    failure = None
    t0 = time.perf_counter()
    for attempt in (1, 2):
        stop = Stop()
        timer = threading.Timer(task["timeout"], stop.request)
        timer.daemon = True
        timer.start()
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                scenario = Scenario.from_dict(task["scenario"])
                options = {}
                if task["engine"] == "fmpy":
                    options = {"fmu_dir": work / "fmus", "scratch_beside": work / "run"}
                result = run(scenario, variant=task["variant"], engine=task["engine"], stop=stop, **options)
            return {"case": task["case"], "variant": task["variant"], "summary": result.summary,
                    "attempts": attempt, "case_wall_s": time.perf_counter() - t0, "worker": _worker()}
        except Interrupted as exc:
            failure = (f"timed out: longer than case_timeout = {task['timeout']:g} s of wall time (stopped {exc.where})",
                       f"Interrupted: stopped {exc.where} after case_timeout = {task['timeout']:g} s\n")
        except Exception as exc:
            failure = (f"{type(exc).__name__}: {' '.join(str(exc).split())}"[:500], traceback.format_exc())
        finally:
            timer.cancel()
    return {"case": task["case"], "variant": task["variant"], "summary": None, "attempts": 2,
            "error": failure[0], "traceback": failure[1], "case_wall_s": time.perf_counter() - t0,
            "worker": _worker()}


def _worker() -> str:
    return f"{HOST}-{os.getpid()}"


def warm_up() -> str:
    """Import what a case needs (run on every worker before the first batch, so that all import at once)."""
    from fmu_src import design  # noqa: F401  cvxpy
    from . import api  # noqa: F401  casadi, the law

    return _worker()


def worst_case_signals(task: dict):
    """Rerun one case on a worker for its signals (the worst case's plots): (signals, scenario dict)."""
    from fmu_src.scenario import Scenario

    from .api import run

    with warnings.catch_warnings(), contextlib.ExitStack() as stack:
        warnings.simplefilter("ignore")
        options = {}
        if task["engine"] == "fmpy":
            work = stack.enter_context(scratch(Path(tempfile.gettempdir()) / "unicycle-cosim-sweep"))
            options = {"fmu_dir": work / "fmus", "scratch_beside": work / "run"}
        result = run(Scenario.from_dict(task["scenario"]), variant=task["variant"], engine=task["engine"], **options)
    return result.signals


# ----------------------------------------------------------------------------------------------- the client
@dataclass
class SweepResult:
    """A finished campaign: its rows (sorted by case and variant), the ``campaign.json`` document and folder."""

    rows: list[dict]
    document: dict
    out: Path
    table: Path
    ran: int


def _task(campaign: Campaign, case: int, variant: str) -> dict:
    return {"case": case, "variant": variant, "engine": campaign.engine, "scenario": campaign.scenario_dict(case),
            "timeout": campaign.case_timeout}


def batch_size(pending: int, workers: int) -> int:
    """About four batches per worker, at most ``MAX_BATCH`` cases each."""
    return max(1, min(MAX_BATCH, math.ceil(pending / (4 * max(1, workers)))))


@contextlib.contextmanager
def cluster(workers: int | None = None, scheduler: str | None = None):
    """A Dask ``Client``: on a ``LocalCluster`` of ``workers`` processes with one thread each, or connected to the
    scheduler at ``scheduler``; yields (client, number of workers, description)."""
    from distributed import Client, LocalCluster

    if scheduler is not None:
        try:
            client = Client(scheduler, timeout=CONNECT_TIMEOUT)
        except (OSError, TimeoutError, ValueError) as exc:
            raise OutputError(f"--scheduler {scheduler}: no Dask scheduler answers there in {CONNECT_TIMEOUT:g} s "
                              f"({' '.join(str(exc).split())[:200]})") from None
        try:
            n = len(client.scheduler_info().get("workers", {}))
            yield client, max(1, n), f"the Dask scheduler at {scheduler} ({n} workers)"
        finally:
            client.close()
        return
    with _sigint_held():  # the worker processes inherit it: Ctrl-C in a terminal stops the client, not them
        # CRITICAL: Dask's ERROR lines (e.g. a busy worker's heartbeat to the scheduler closed by an interrupt) tell
        # the user nothing the sweep does not report itself (each case's error and traceback are in its table)
        local = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None,
                             silence_logs=logging.CRITICAL)
    try:
        client = Client(local)
        try:
            yield client, workers, f"{workers} local worker process{'es' if workers != 1 else ''}"
        finally:
            client.close()
    finally:
        local.close()


@contextlib.contextmanager
def _sigint_held():
    """SIGINT blocked, not ignored, while the block runs (in the main thread; elsewhere nothing changes), the
    previous signal mask restored after.

    A thread or process started meanwhile inherits the blocked signal (the mask survives fork and exec), so a Ctrl-C
    sent to the terminal's process group never reaches the local workers: the client stops the campaign and closes
    them itself.  A SIGINT that reaches the client during the block waits, pending, and goes to its handler when
    the block ends, so the stop it asks for is not lost (ignoring SIGINT here lost it).  The multiprocessing
    resource tracker is started first, as starting it unblocks the signals of the thread that does.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    from multiprocessing import resource_tracker

    resource_tracker.ensure_running()
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


def check_out(out: Path, campaign: Campaign, resume: bool, root: Path | None) -> list[dict] | None:
    """Check the campaign folder before any work: its finished rows when resuming one, else None (a new campaign
    replaces the folder as a whole).  ``OutputError`` for a folder that must not be written; ``CampaignError`` when
    the folder holds another campaign than the one to resume."""
    Staged(out, "campaign folder", root=root).check()
    if not resume or not out.exists():
        return None
    recorded = out / CAMPAIGN_FILE
    if not owns_folder(out) or not recorded.is_file():
        raise OutputError(f"campaign folder '{out}' holds no {CAMPAIGN_FILE} written by a sweep, so there is "
                          "nothing to resume; run without --resume to start a new campaign there")
    try:
        before = Campaign.from_dict(read(recorded))
    except CampaignError as exc:
        raise CampaignError(f"--resume: {recorded} cannot be read back ({exc})") from None
    old, new = before.to_dict(), campaign.to_dict()
    differ = [k for k in new if old.get(k) != new.get(k) and k != "cases"]
    if differ:
        raise CampaignError(f"--resume: the campaign in '{out}' differs from the one given in "
                            f"{', '.join(differ)}; give the same campaign file and options as when it started "
                            "(only --cases may change)")
    tables = [out / name for name in report.TABLE_NAMES.values() if (out / name).is_file()]
    if not tables:
        return []
    table = tables[0]
    if table.suffix == ".parquet" and report.table_format() != "parquet":
        raise OutputError(f"--resume: '{table}' needs pyarrow to be read; install it or start a new campaign")
    keys = {(c, v) for c in range(max(campaign.cases, before.cases)) for v in campaign.variants}
    rows = report.read_table(table)
    if any((r.get("case"), r.get("variant")) not in keys for r in rows):
        raise CampaignError(f"--resume: '{table}' holds cases that are not in the campaign")
    return [r for r in rows if r["case"] < campaign.cases]


def sweep(campaign: Campaign, out: str | Path, workers: int | None = None, scheduler: str | None = None,
          resume: bool = False, root: str | Path | None = None, stop: Stop | None = None, progress=None,
          announce=None) -> SweepResult:
    """Run ``campaign`` into the folder ``out`` and write its report.

    Parameters
    ----------
    campaign : the validated campaign (overrides applied).
    out : the campaign folder; with ``root``, it must lie under ``root`` (the default ``results/``).
    workers : local worker processes (default: the number of CPUs); not with ``scheduler``.
    scheduler : address of a running Dask scheduler.
    resume : keep the finished cases of the campaign already in ``out`` and run the others (a missing folder
        starts the campaign); the campaign must be the one in ``out`` but for its number of cases: with fewer, the
        rows of the cases beyond are dropped, with more, the new cases run (case i is drawn from (seed, i) alone).
    stop : a ``Stop`` whose request cancels the batches not finished (``Interrupted``).
    progress : ``progress(done, total, counts)``, called at the start and after every batch.
    announce : ``announce(text)``, called with one line saying what runs where, once the cluster is up.

    Raises
    ------
    CampaignError, OutputError : the user's input (a bad folder, a campaign that differs from the one to resume,
        a scheduler that does not answer).
    Interrupted : ``stop`` was requested; the finished batches are in the table.
    """
    out, stop = Path(out), stop or Stop()
    if workers is not None and not 1 <= workers <= MAX_WORKERS:
        raise CampaignError(f"--workers: must lie in [1, {MAX_WORKERS}], got {workers}")
    workers = workers or os.cpu_count() or 1
    kept = check_out(out, campaign, resume, root)
    fmt = report.table_format()
    table = out / report.TABLE_NAMES[fmt]
    rows = {(r["case"], r["variant"]): r for r in kept or []}
    todo = [(c, v) for c in range(campaign.cases) for v in campaign.variants if (c, v) not in rows]
    total = campaign.cases * len(campaign.variants)
    t0 = time.perf_counter()

    def save():
        ordered = [rows[k] for k in sorted(rows)]
        report.write_file(out, table.name, lambda p: report.write_table(ordered, p, fmt))
        for other in report.TABLE_NAMES.values():  # a table of the other format from an earlier run goes
            if other != table.name and (out / other).exists():
                (out / other).unlink()

    stop.check(f"before the campaign started ({len(rows)} of {total} cases)")  # e.g. a Ctrl-C during the imports
    with cluster(workers if scheduler is None else None, scheduler) as (client, n_workers, where):
        stop.check(f"before the campaign started ({len(rows)} of {total} cases)")
        if kept is None:  # the folder is written once the cluster answers, so a refusal leaves nothing
            with Staged(out, "campaign folder", root=root) as folder:
                (folder / CAMPAIGN_FILE).write_text(_campaign_text(campaign))
        else:  # resuming, perhaps with another number of cases: the first ones are the same (drawn from (seed, i))
            report.write_file(out, CAMPAIGN_FILE, lambda p: Path(p).write_text(_campaign_text(campaign)))
        kept = kept or []
        size = batch_size(len(todo), n_workers)
        if announce:
            announce(f"campaign {campaign.name}: {total} cases ({len(rows)} done), engine {campaign.engine}, on "
                     f"{where}, batches of {size} -> {out}/")
        if progress:
            progress(len(rows), total, report.counts(rows.values()))
        if todo:
            client.run(warm_up)
        pending, t_cases = {}, time.perf_counter()
        for i in range(0, len(todo), size):
            batch = todo[i:i + size]
            pending[_submit(client, campaign, batch)] = batch
        try:
            while pending:
                if stop.requested:
                    kept_in = (f"kept in {table}; --resume continues" if table.is_file() else
                               f"none had finished, so there is no {table.name}")
                    stop.check(f"after {len(rows)} of {total} cases ({kept_in})")
                finished = [f for f in pending if f.done()]
                if not finished:
                    time.sleep(0.05)
                    continue
                for f in finished:
                    batch = pending.pop(f)
                    if f.status == "finished":
                        for res in f.result():
                            rows[(res["case"], res["variant"])] = report.case_row(campaign, res)
                    elif len(batch) > 1:  # a batch that killed workers: each of its cases alone
                        for key in batch:
                            pending[_submit(client, campaign, [key])] = [key]
                        continue
                    else:
                        rows[batch[0]] = report.case_row(campaign, _lost(batch[0], f))
                    save()
                    if progress:
                        progress(len(rows), total, report.counts(rows.values()))
        finally:
            if pending:
                client.cancel(list(pending))
        t_cases = time.perf_counter() - t_cases
        if not todo:  # nothing ran: the table as the campaign has it (fewer cases on --resume, or none yet)
            save()
        ordered = [rows[k] for k in sorted(rows)]
        stop.check("while writing the report")
        reproducers = report.write_reproducers(out, campaign, ordered)
        worst = next((r for r in report.worst_rows(ordered, len(ordered)) if r["outcome"] != "error"), None)
        worst_plot = None
        if worst is not None:
            stop.check("while writing the report")
            task = _task(campaign, worst["case"], worst["variant"])
            signals = client.submit(worst_case_signals, task, pure=False).result()
            from fmu_src.scenario import Scenario

            worst_plot = (worst, signals, Scenario.from_dict(task["scenario"]))
    stop.check("while writing the report")
    report.write_plots(out, campaign, ordered, worst_plot)
    run_info = {"workers": n_workers, "scheduler": scheduler, "engine": campaign.engine, "batch_size": size,
                "resumed_with": len(kept), "ran": len(todo), "cases_wall_s": t_cases,
                "wall_time_s": time.perf_counter() - t0,
                "table": table.name}
    doc = report.campaign_document(campaign, ordered, run_info, reproducers)
    stop.check("while writing the report")
    report.write_document(out, doc)
    return SweepResult(rows=ordered, document=doc, out=out, table=table, ran=len(todo))


def _campaign_text(campaign: Campaign) -> str:
    return toml_text(campaign.to_dict(), header=(f"The campaign {campaign.name} as it runs in this folder (every "
                                                 "option applied); unicycle-cosim sweep --resume compares against it."))


def _submit(client, campaign: Campaign, batch: list[tuple[int, str]]):
    tasks = [_task(campaign, c, v) for c, v in batch]
    return client.submit(run_batch, tasks, pure=False)


def _lost(key: tuple[int, str], future) -> dict:
    """The result of a case whose task failed on the cluster (its worker died each time it ran it)."""
    exc = future.exception()
    tb = "".join(traceback.format_exception(type(exc), exc, future.traceback()))
    return {"case": key[0], "variant": key[1], "summary": None, "attempts": 0,
            "error": f"the task failed on the cluster: {type(exc).__name__}: {' '.join(str(exc).split())}"[:500],
            "traceback": tb, "case_wall_s": None, "worker": None}


_ADDRESS = re.compile(r"(?:(?:tcp|tls)://)?(?:[A-Za-z0-9._-]+|\[[0-9A-Fa-f:.]+\]):[0-9]{1,5}")


def finished_or_swept(campaign: Campaign, out: Path, workers: int | None = None) -> tuple[dict, list[dict], bool]:
    """(``campaign.json`` document, rows, read back?) of ``campaign`` in the folder ``out``: a folder that already
    holds the whole campaign (``check_out`` checks it is the same one) is read back, with the figures of the run
    that made it; otherwise the campaign is swept into it on ``workers``, resuming what it holds."""
    kept = check_out(Path(out), campaign, resume=True, root=None)
    if kept is not None and len(kept) == campaign.cases * len(campaign.variants):
        return json.loads((Path(out) / report.DOCUMENT_FILE).read_text()), kept, True
    result = sweep(campaign, out, workers=workers, resume=True)
    return result.document, result.rows, False


def check_scheduler(address: str) -> None:
    """Refuse (``CampaignError``) a scheduler address that is not ``[tcp://|tls://]host:port``."""
    if not _ADDRESS.fullmatch(address) or not 0 < int(address.rsplit(":", 1)[1]) < 65536:
        raise CampaignError(f"--scheduler: expected an address such as tcp://host:8786, got {address!r:.80}")


def exit_status(counts: dict) -> int:
    """0 every case kept its constraints, 3 some case violated one, 1 some case errored (before 3)."""
    if counts["error"]:
        return 1
    if counts["violated"]:
        return 3
    return 0
