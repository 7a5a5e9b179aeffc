"""Fuzzing of an FMU's C API: random sequences of FMI 2.0 calls, run in child processes so that a crash is seen.

Used by ``tests/test_fmi_fuzz.py`` (a bounded campaign in CI) and ``benchmarks/fuzz_fmus.py`` (a long one).

A *sequence* is a list of calls (JSON-serialisable lists ``[name, *arguments]``) made by :func:`sequence` from a
seeded ``random.Random``: an instantiation, then life-cycle calls in any order (also the wrong one), sets and gets
of random value references (the model's, unknown ones, the shim's hidden ones) with NaN, infinite, huge, tiny and
wrong-typed values and strings that are not UTF-8, steps of any size and time, FMU states got, set, freed twice,
serialised into short buffers, deserialised from mutated and forged blobs.  The child
(``python fmi_fuzz.py FMU_DIR``, sequences on stdin, one JSON line per sequence on stdout) checks after every call:

* the status is one of fmi2OK, fmi2Warning, fmi2Discard, fmi2Error (never fmi2Fatal, never another number);
* no Real output read with fmi2OK, and none after a successful step, is NaN or infinite;
* at the end the instance still works: fmi2Reset, initialisation with valid inputs and three steps return fmi2OK
  with finite outputs;

and the parent (:func:`run_batches`) sees a child that dies or hangs, then replays that batch one sequence per
child to name the sequence that kills it.
"""
from __future__ import annotations

import ctypes
import json
import math
import random
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

HERE = Path(__file__).resolve().parent
HIDDEN = (2147483000, 2147483001, 2147483002)
REALS = (0.0, -0.0, 1.0, -1.0, 1e-3, 0.05, 1.5, 9.0, -5.0, 1e10, 1e308, -1e308, 5e-324, math.nan, math.inf,
         -math.inf)
INTEGERS = (0, 1, -1, 2, 7, 1000, 2 ** 31 - 1, -2 ** 31)
STRINGS = ("corrected", "paper", "paper-published", "figure_eight", "circle", "constant", "sinusoid",
           "piecewise_random", "euler", "rk4", "", "x" * 5000, "../../../../etc/passwd", "%s%s%n%p", "\u00e9t\u00e9")
BAD_STRINGS = (b"\xff\xfe", b"\xc0\xaf", b"\xed\xa0\x80", b"corr\xe9cted")
STEPS = (1e-3, 1e-3, 1e-3, 1e-3, 0.05, 0.0, -1e-3, math.nan, math.inf, 1e300, 5e-324, 0.5)
OK, WARNING, DISCARD, ERROR, FATAL = range(5)


# ----------------------------------------------------------------------------------------------- generation
def model_info(fmu_dir: Path) -> dict:
    """What the generator needs of an FMU: identifier, GUID, variables (name, vr, type, causality)."""
    from fmpy import read_model_description

    md = read_model_description(str(fmu_dir))
    return {"id": md.coSimulation.modelIdentifier, "guid": md.guid,
            "variables": [(v.name, v.valueReference, v.type, v.causality) for v in md.modelVariables]}


def _value(rng: random.Random, kind: str):
    if kind == "Real":
        return rng.choice(REALS) if rng.random() < 0.7 else rng.uniform(-3.0, 3.0)
    if kind == "Integer":
        return rng.choice(INTEGERS)
    if kind == "Boolean":
        return rng.choice((0, 1, 2, -1))
    if rng.random() < 0.2:
        return {"hex": rng.choice(BAD_STRINGS).hex()}
    return rng.choice(STRINGS)


def _references(rng: random.Random, info: dict, kind: str) -> list:
    own = [vr for _, vr, t, _ in info["variables"] if t == kind] or [0]
    count = rng.choice((1, 1, 1, 2, 3))
    out = []
    for _ in range(count):
        r = rng.random()
        if r < 0.8:
            out.append(rng.choice(own))
        elif r < 0.9:
            out.append(rng.choice(HIDDEN))
        else:
            out.append(rng.choice((len(info["variables"]) + 3, 99999, 2 ** 31 - 1, 2 ** 32 - 1)))
    return out


def _mutation(rng: random.Random) -> list:
    return rng.choice((["flip", rng.randrange(1 << 16)], ["truncate", rng.randrange(1, 200)],
                       ["extend", rng.randrange(1, 64)], ["random", rng.randrange(0, 600)],
                       ["forge", rng.choice(("model", "guid", "phase", "time", "variable", "internal", "extra",
                                             "nesting", "nan"))], ["valid"]))


def sequence(rng: random.Random, info: dict, length: int) -> list:
    """One random call sequence of about ``length`` calls for the FMU described by ``info``."""
    calls: list = []
    if rng.random() < 0.05:
        calls.append(["instantiate_bad", rng.choice(("guid", "name", "type", "resources", "memory"))])
    calls.append(["instantiate", rng.random() < 0.3])
    if rng.random() < 0.8:  # most sequences get past initialisation, so that steps and states are exercised
        calls += [["setup", 0.0, rng.choice((None, 40.0))], ["enter"], ["exit"]]
    kinds = ("Real", "Real", "Real", "Integer", "Boolean", "String")
    for _ in range(length):
        r = rng.random()
        if r < 0.22:
            calls.append(["step", rng.random() < 0.8, rng.choice(STEPS) if rng.random() < 0.5 else 1e-3])
        elif r < 0.42:
            kind = rng.choice(kinds)
            refs = _references(rng, info, kind)
            calls.append(["set", kind, refs, [_value(rng, kind) for _ in refs]])
        elif r < 0.55:
            kind = rng.choice(kinds)
            calls.append(["get", kind, _references(rng, info, kind)])
        elif r < 0.62:
            calls.append(["get_state"])
        elif r < 0.68:
            calls.append(["set_state", rng.choice(("last", "last", "first", "freed", "bogus"))])
        elif r < 0.72:
            calls.append(["free_state", rng.choice(("last", "first", "freed", "bogus", "null"))])
        elif r < 0.77:
            calls.append(["serialize", rng.choice(("last", "freed", "bogus")), rng.choice(("exact", "short",
                                                                                            "long", "null"))])
        elif r < 0.85:
            calls.append(["deserialize", _mutation(rng), rng.random() < 0.7])
        elif r < 0.89:
            calls.append([rng.choice(("setup", "enter", "exit", "terminate", "reset")),
                          rng.choice(REALS), rng.choice((None, 1.0, -1.0, math.nan))])
        elif r < 0.92:
            calls.append(["null_arrays", rng.choice(kinds), rng.random() < 0.5])
        elif r < 0.95:
            calls.append(["status", rng.randrange(5)])
        elif r < 0.97:
            calls.append(["unsupported", rng.randrange(4)])
        else:
            calls.append(["debug", rng.random() < 0.5])
    if rng.random() < 0.05:
        calls.append(["use_after_free"])
    return calls


def sequences(info: dict, count: int, seed: int, length: int = 30) -> list:
    """``count`` sequences, the k-th made from ``random.Random(f"{seed}-{info['id']}-{k}")``."""
    return [sequence(random.Random(f"{seed}-{info['id']}-{k}"), info, length) for k in range(count)]


# ----------------------------------------------------------------------------------------------- the child
class _Child:
    """Runs sequences against the FMU's binary with raw ctypes calls."""

    def __init__(self, fmu_dir: Path):
        sys.path.insert(0, str(HERE))
        from conftest import fmi2_callbacks

        self.info = model_info(fmu_dir)
        self.dir = fmu_dir
        self.lib = ctypes.CDLL(str(fmu_dir / "binaries" / "linux64" / f"{self.info['id']}.so"))
        self.lib.fmi2Instantiate.restype = ctypes.c_void_p
        self.callbacks = fmi2_callbacks(lambda *a: None)
        self.resources = (fmu_dir / "resources").as_uri().encode()
        self.outputs = [vr for _, vr, t, c in self.info["variables"] if t == "Real" and c == "output"]
        self.inputs = [(vr, name) for name, vr, t, c in self.info["variables"] if c == "input"]

    # -- helpers
    def _status(self, st, name: str, problems: list, stats: Counter) -> int:
        stats[st] += 1
        if st not in (OK, WARNING, DISCARD, ERROR):
            problems.append(f"{name} returned status {st}")
        return st

    def _real_outputs_finite(self, c) -> bool:
        n = len(self.outputs)
        if not n:
            return True
        values = (ctypes.c_double * n)()
        st = self.lib.fmi2GetReal(c, (ctypes.c_uint * n)(*self.outputs), ctypes.c_size_t(n), values)
        return st != OK or all(math.isfinite(v) for v in values)

    def _sane_inputs(self, c) -> None:
        sane = {"x": 1.5, "y": 1.5, "theta": 1.5, "x_d": 1.0, "y_d": 0.0, "theta_d": 1.5707963267948966,
                "v_d": 0.42, "omega_d": 0.0, "v": 0.1, "omega": 0.1}
        for vr, name in self.inputs:
            self.lib.fmi2SetReal(c, (ctypes.c_uint * 1)(vr), ctypes.c_size_t(1),
                                 (ctypes.c_double * 1)(sane.get(name, 0.0)))

    def _blob(self, c, handle) -> bytes:
        size = ctypes.c_size_t()
        if self.lib.fmi2SerializedFMUstateSize(c, handle, ctypes.byref(size)) != OK:
            return b""
        buf = ctypes.create_string_buffer(max(size.value, 1))
        if self.lib.fmi2SerializeFMUstate(c, handle, buf, size) != OK:
            return b""
        return buf.raw[:size.value]

    @staticmethod
    def _mutate(blob: bytes, how: list, rng: random.Random) -> bytes:
        sys.path.insert(0, str(HERE))
        from conftest import STATE_HEADER, frame_state, tamper_state

        kind = how[0]
        if kind == "valid" or not blob:
            return blob if kind == "valid" else bytes(rng.randrange(256) for _ in range(64))
        if kind == "flip":
            data = bytearray(blob)
            data[how[1] % len(data)] ^= 1 << (how[1] % 8)
            return bytes(data)
        if kind == "truncate":
            return blob[:max(0, len(blob) - how[1])]
        if kind == "extend":
            return blob + bytes(how[1])
        if kind == "random":
            return bytes(rng.randrange(256) for _ in range(how[1]))
        forge = how[1]
        if forge == "nesting":
            return frame_state(b"[" * 50000 + b"]" * 50000)
        if forge == "nan":
            return frame_state(blob[STATE_HEADER:].replace(b'"time":', b'"time":NaN,"t":', 1))

        def change(p):
            if forge == "model":
                p["model"] = "Other"
            elif forge == "guid":
                p["guid"] = "{0}"
            elif forge == "phase":
                p["phase"] = "hacked"
            elif forge == "time":
                p["time"] = 1e309 if p["time"] is not None else "now"
            elif forge == "variable":
                name = rng.choice(sorted(p["variables"]))
                p["variables"][name] = rng.choice(("text", 1e300, None, [1], True, 2 ** 40))
            elif forge == "internal":
                p["internal"] = {"x": [1.0] * 3} if p["internal"] is None else {**p["internal"], "extra": 1}
            else:
                p["unexpected"] = 1
        return tamper_state(blob, change)

    # -- one sequence
    def run(self, calls: list, rng_seed: int) -> dict:
        lib, problems, stats = self.lib, [], Counter()
        rng = random.Random(rng_seed)
        c, t_now, handles, freed, blob = None, 0.0, [], [], b""
        count = 0
        for call in calls:
            name, args = call[0], call[1:]
            count += 1
            st = None
            if name == "instantiate_bad":
                guid = b"{bad}" if args[0] == "guid" else self.info["guid"].encode()
                iname = None if args[0] == "name" else b"x"
                itype = 0 if args[0] == "type" else 1
                res = None if args[0] == "resources" else self.resources
                cbs = self.callbacks
                if args[0] == "memory":
                    from fmpy.fmi2 import fmi2CallbackFunctions
                    cbs = fmi2CallbackFunctions()
                    cbs.logger = self.callbacks.logger
                if lib.fmi2Instantiate(iname, itype, guid, res, ctypes.byref(cbs), 0, 0) is not None:
                    problems.append(f"fmi2Instantiate accepted a bad {args[0]}")
                continue
            if name == "instantiate":
                c = lib.fmi2Instantiate(b"fuzz", 1, self.info["guid"].encode(), self.resources,
                                        ctypes.byref(self.callbacks), 0, int(bool(args[0])))
                if c is None:
                    problems.append("fmi2Instantiate failed with valid arguments")
                    break
                c = ctypes.c_void_p(c)
                continue
            if name == "setup":
                t0 = args[0] if isinstance(args[0], float) else 0.0
                stop = args[1]
                st = lib.fmi2SetupExperiment(c, 0, ctypes.c_double(0.0), ctypes.c_double(t0),
                                             int(stop is not None), ctypes.c_double(stop or 0.0))
                if st == OK:
                    t_now = t0
            elif name == "enter":
                st = lib.fmi2EnterInitializationMode(c)
            elif name == "exit":
                st = lib.fmi2ExitInitializationMode(c)
            elif name == "terminate":
                st = lib.fmi2Terminate(c)
            elif name == "reset":
                st = lib.fmi2Reset(c)
                t_now = 0.0
            elif name == "step":
                h = args[1]
                t = t_now if args[0] else rng.choice((t_now + 1.0, -1.0, math.nan, t_now - 1e-3))
                st = lib.fmi2DoStep(c, ctypes.c_double(t), ctypes.c_double(h), 1)
                if st == OK:
                    t_now = t + h
                    if not self._real_outputs_finite(c):
                        problems.append(f"non-finite Real output after fmi2DoStep({t}, {h})")
            elif name in ("set", "get"):
                st = self._get_set(c, name, *args, problems)
            elif name == "null_arrays":
                kind, null_refs = args
                ctype = {"Real": ctypes.c_double, "Integer": ctypes.c_int, "Boolean": ctypes.c_int,
                         "String": ctypes.c_char_p}[kind]
                refs = None if null_refs else (ctypes.c_uint * 1)(0)
                vals = None if not null_refs else (ctype * 1)()
                st = getattr(lib, f"fmi2Get{kind}")(c, refs, ctypes.c_size_t(1), vals)
            elif name == "get_state":
                h = ctypes.c_void_p()
                st = lib.fmi2GetFMUstate(c, ctypes.byref(h))
                if st == OK:
                    handles.append(h.value)
                    blob = self._blob(c, h)
            elif name in ("set_state", "free_state", "serialize"):
                which = args[0]
                handle = {"last": handles[-1] if handles else None, "first": handles[0] if handles else None,
                          "freed": freed[-1] if freed else 0x10, "bogus": 0xdeadbeef, "null": None}[which]
                if name == "set_state":
                    st = lib.fmi2SetFMUstate(c, ctypes.c_void_p(handle))
                elif name == "free_state":
                    h = ctypes.c_void_p(handle)
                    st = lib.fmi2FreeFMUstate(c, ctypes.byref(h))
                    if st == OK and handle in handles:
                        handles.remove(handle)
                        freed.append(handle)
                else:
                    size = ctypes.c_size_t()
                    st0 = lib.fmi2SerializedFMUstateSize(c, ctypes.c_void_p(handle), ctypes.byref(size))
                    self._status(st0, "fmi2SerializedFMUstateSize", problems, stats)
                    n = {"exact": size.value, "short": max(0, size.value - 7), "long": size.value + 99,
                         "null": 16}[args[1]]
                    buf = None if args[1] == "null" else ctypes.create_string_buffer(max(n, 1))
                    st = lib.fmi2SerializeFMUstate(c, ctypes.c_void_p(handle), buf, ctypes.c_size_t(n))
            elif name == "deserialize":
                data = self._mutate(blob, args[0], rng)
                h = ctypes.c_void_p()
                buf = ctypes.create_string_buffer(data, max(len(data), 1))
                st = lib.fmi2DeSerializeFMUstate(c, buf, ctypes.c_size_t(len(data)), ctypes.byref(h))
                if st == OK:
                    handles.append(h.value)
                    if args[1]:
                        st = self._status(st, "fmi2DeSerializeFMUstate", problems, stats)
                        st = lib.fmi2SetFMUstate(c, h)
            elif name == "status":
                kind = args[0]
                fn, ctype = [("fmi2GetStatus", ctypes.c_int), ("fmi2GetRealStatus", ctypes.c_double),
                             ("fmi2GetIntegerStatus", ctypes.c_int), ("fmi2GetBooleanStatus", ctypes.c_int),
                             ("fmi2GetStringStatus", ctypes.c_char_p)][kind]
                value = ctype()
                st = getattr(lib, fn)(c, ctypes.c_int(rng.randrange(4)), ctypes.byref(value))
            elif name == "unsupported":
                fn = ("fmi2GetDirectionalDerivative", "fmi2SetRealInputDerivatives", "fmi2GetRealOutputDerivatives",
                      "fmi2CancelStep")[args[0]]
                st = lib.fmi2CancelStep(c) if fn == "fmi2CancelStep" else getattr(lib, fn)(
                    c, (ctypes.c_uint * 1)(0), ctypes.c_size_t(1), (ctypes.c_int * 1)(1), (ctypes.c_double * 1)(0.0))
            elif name == "debug":
                st = lib.fmi2SetDebugLogging(c, int(args[0]), ctypes.c_size_t(0), None)
            elif name == "crash_for_test":  # only for the harness's own test: a segmentation fault
                ctypes.string_at(0)
            elif name == "use_after_free":
                lib.fmi2FreeInstance(c)
                st = lib.fmi2DoStep(c, ctypes.c_double(t_now), ctypes.c_double(1e-3), 1)
                if st != ERROR:
                    problems.append(f"fmi2DoStep on a freed instance returned {st}")
                c = None
                break
            self._status(st, f"{name}{args}", problems, stats)
        if c is not None:
            self._recover(c, problems)
            lib.fmi2FreeInstance(c)
        return {"calls": count, "statuses": dict(stats), "problems": problems}

    def _get_set(self, c, op, kind, refs, *rest):
        problems = rest[-1]
        values = rest[0] if op == "set" else None
        n = len(refs)
        ctype = {"Real": ctypes.c_double, "Integer": ctypes.c_int, "Boolean": ctypes.c_int,
                 "String": ctypes.c_char_p}[kind]
        vrs = (ctypes.c_uint * n)(*refs)
        if op == "set":
            if kind == "String":
                items = [bytes.fromhex(v["hex"]) if isinstance(v, dict) else v.encode() for v in values]
            else:
                items = values
            return getattr(self.lib, f"fmi2Set{kind}")(c, vrs, ctypes.c_size_t(n), (ctype * n)(*items))
        out = (ctype * n)()
        st = getattr(self.lib, f"fmi2Get{kind}")(c, vrs, ctypes.c_size_t(n), out)
        own = {vr for _, vr, t, _ in self.info["variables"] if t == "Real"}
        if kind == "Real" and st == OK and any(r in own and not math.isfinite(v) for r, v in zip(refs, out)):
            problems.append(f"fmi2GetReal returned a non-finite value for {refs}")
        return st

    def _recover(self, c, problems: list) -> None:
        """After whatever happened: fmi2Reset and a short valid run must work."""
        lib = self.lib
        statuses = [lib.fmi2Reset(c),
                    lib.fmi2SetupExperiment(c, 0, ctypes.c_double(0.0), ctypes.c_double(0.0), 0,
                                            ctypes.c_double(0.0)),
                    lib.fmi2EnterInitializationMode(c)]
        self._sane_inputs(c)
        statuses.append(lib.fmi2ExitInitializationMode(c))
        for k in range(3):
            statuses.append(lib.fmi2DoStep(c, ctypes.c_double(k * 1e-3), ctypes.c_double(1e-3), 1))
        if any(s != OK for s in statuses):
            problems.append(f"the instance did not recover after fmi2Reset: statuses {statuses}")
        elif not self._real_outputs_finite(c):
            problems.append("non-finite output after recovery")


def _child_main(fmu_dir: str) -> None:
    child = _Child(Path(fmu_dir))
    for line in sys.stdin:
        job = json.loads(line)
        result = child.run(job["calls"], job["index"])
        print(json.dumps({"index": job["index"], **result}), flush=True)


# ----------------------------------------------------------------------------------------------- the parent
def _run_child(fmu_dir: Path, jobs: list, timeout: float) -> tuple[dict, str]:
    """Run ``jobs`` in one child; return ({index: result}, how it ended: "ok", "crash <code>" or "timeout")."""
    text = "".join(json.dumps(j) + "\n" for j in jobs)
    try:
        proc = subprocess.run([sys.executable, str(Path(__file__).resolve()), str(fmu_dir)], input=text,
                              capture_output=True, text=True, timeout=timeout)
        out, end = proc.stdout, "ok" if proc.returncode == 0 else f"crash {proc.returncode}: {proc.stderr[-500:]}"
    except subprocess.TimeoutExpired as exc:
        out = exc.stdout.decode() if isinstance(exc.stdout, bytes) else (exc.stdout or "")
        end = "timeout"
    results = {}
    for line in out.splitlines():
        if line.startswith("{"):
            r = json.loads(line)
            results[r["index"]] = r
    return results, end


def run_batches(fmu_dir: Path, calls: list, batch: int = 100, timeout: float = 600.0) -> dict:
    """Run every sequence of ``calls`` (batches of ``batch`` per child); a batch whose child dies or hangs is
    replayed one sequence per child.  Returns {"sequences", "calls", "statuses", "problems", "crashes",
    "wall_s"}: problems and crashes name the sequence index."""
    t0 = time.perf_counter()
    jobs = [{"index": k, "calls": seq} for k, seq in enumerate(calls)]
    results, crashes = {}, []
    for start in range(0, len(jobs), batch):
        chunk = jobs[start:start + batch]
        got, end = _run_child(fmu_dir, chunk, timeout)
        results.update(got)
        if end != "ok" or len(got) != len(chunk):
            for job in chunk:
                if job["index"] in got and end == "ok":
                    continue
                alone, how = _run_child(fmu_dir, [job], timeout)
                results.update(alone)
                if how != "ok" or job["index"] not in alone:
                    crashes.append({"sequence": job["index"], "how": how, "calls": job["calls"]})
    statuses: Counter = Counter()
    problems = []
    for k, r in sorted(results.items()):
        statuses.update({int(s): n for s, n in r["statuses"].items()})
        problems += [{"sequence": k, "problem": p} for p in r["problems"]]
    return {"sequences": len(results), "calls": sum(r["calls"] for r in results.values()),
            "statuses": {str(k): statuses[k] for k in sorted(statuses)}, "problems": problems, "crashes": crashes,
            "wall_s": time.perf_counter() - t0}


if __name__ == "__main__":
    _child_main(sys.argv[1])
