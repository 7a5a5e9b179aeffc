"""The rules of every document the tool reads, and the limits that cross layers, each stated once.

The documents are the scenario TOML (``fmu_src.scenario``), its waypoint table (``fmu_src.reference``), the campaign
TOML (``orchestrator.campaign``) and the command line's values (``orchestrator.cli``, ``orchestrator.api``).  Each
rule here refuses a value with a ``DocumentError`` of one line naming the field (or the file) and the rule; every
document's own error derives from it, and the command line maps it to exit status 2.  The rules are applied when a
document is read, before any design, build or simulation, so that a value a later layer (the FMI Integer of a
plant parameter, the C plant, the MPC) cannot carry is refused at the door rather than after minutes of work.
"""

from __future__ import annotations

import math
import re
import reprlib
import tomllib
from pathlib import Path

# ----------------------------------------------------------------------------------------------- cross-layer limits
FMI_INTEGER = (-2 ** 31, 2 ** 31 - 1)
"""The range of an FMI 2.0 Integer (``fmi2Integer``, a C ``int`` of 32 bits): every Integer start value and
parameter of the FMUs, among them the plant's perturbation seeds ``d1_seed`` and ``d2_seed``."""

MAX_SEED = FMI_INTEGER[1]
"""Largest perturbation seed (``perturbations.d1.seed``, a campaign's drawn seeds): the plant FMU's seed parameter is
an FMI Integer; seeds are >= 0."""

MAX_SAMPLING_SEED = 2 ** 63 - 1
"""Largest campaign ``seed`` (the entropy of ``numpy.random.default_rng``, never an FMU value): TOML integers are
signed 64-bit."""

D_MAX_BOUNDS = (0.0, 1.0)
"""The open interval of ``d_max``, the bound of the perturbations: 0 < d_max < 1, so that (1 - d_max) v_max > 0 in
the corrected design and |d_i| <= d_max never reverses an input (eq. (1)).  The scenario, the pythonfmu plant and the
C plant (``UNICYCLE_PLANT_D_MAX_LOWER``/``_UPPER`` in its generated header) apply this one interval."""

MAX_SUBSTEPS = 10_000
"""Most internal sub-steps per communication step of the plant FMU (parameter ``substeps``): each costs an Euler or
RK4 step, so more would let a parameter keep the host waiting (found by the FMU fuzz with substeps = 2^31 - 1)."""

MAX_HORIZON = 50
"""Largest MPC horizon N (``mpc.horizon``; the paper uses N = 5): the MPC's cost grows faster than N, a 0.1 s
in-process run of the corrected variant took 0.14 s at N = 5, 0.85 s at N = 30, 5.5 s at N = 50, 223 s at N = 200."""

MAX_SAMPLES = 10_000_000
"""Largest number of simulation steps ``stop_time / step_size`` (about 2.8 h of simulated time at 1 ms)."""

MAX_MAGNITUDE = 1e9
"""Largest magnitude of any real-valued field, so that products of a few fields stay far inside the float range."""

MAX_FILE_BYTES = 1_000_000
"""Largest document file read [bytes] (a scenario, a campaign, a waypoint table); ``scenarios/paper.toml`` has under
2 kB, a 10,000-line waypoint table 0.58 MB."""

NAME = re.compile(r"[A-Za-z0-9._-]+")
"""The name rule of scenarios and campaigns (their names become folder names): letters, digits, '-', '_', '.', not
'.' or '..'; the longest name is each document's own."""


class DocumentError(ValueError):
    """An invalid document or value the user gave; the message names the field (or the file) and the rule, on one
    line (control characters that a key or a value brought into it are shown escaped).  Every document's error
    (``ScenarioError``, ``CampaignError``, ``UsageError``) derives from it."""

    def __init__(self, message: str):
        super().__init__("".join(c if c.isprintable() else repr(c)[1:-1] for c in str(message)))


class _Short(reprlib.Repr):
    """A short repr of user values for messages: deep or long containers and huge integers are abbreviated."""

    def repr_int(self, x, level):
        return super().repr_int(x, level) if abs(x) < 10 ** 20 else f"<an integer of {x.bit_length()} bits>"


show = _Short().repr
"""A user value for a message: short, whatever its size or depth (an integer of 400 digits shows its bit length)."""


def exact(x: float) -> str:
    """``x`` at full precision in its shortest form (the float's ``repr``, without a trailing ``.0``: 40, 40.00001,
    1e-07), for messages about a value: one rounded for display could contradict the rule the message states
    ("40 s is not a whole number of steps ... use stop_time = 40")."""
    text = repr(float(x))
    return text[:-2] if text.endswith(".0") else text


# ----------------------------------------------------------------------------------------------- values
def finite(value) -> float | None:
    """``value`` as a float if it is a finite int or float (not a bool), else None (an int beyond the float range
    too)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    try:
        number = float(value)
    except OverflowError:
        return None
    return number if math.isfinite(number) else None


def number(path: str, value, integer: bool = False, error: type[DocumentError] = DocumentError) -> float:
    """``value`` as a float (an int if ``integer``): a finite number of magnitude at most ``MAX_MAGNITUDE``;
    else ``error`` naming ``path``.  An integer of any size is compared exactly, never converted to a float first."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise error(f"{path}: expected a number, got {show(value)}")
    if isinstance(value, float) and not math.isfinite(value):
        raise error(f"{path}: must be finite, got {value!r}")
    if abs(value) > MAX_MAGNITUDE:
        raise error(f"{path}: magnitude must be at most {MAX_MAGNITUDE:g}, got {show(value)}")
    if integer and int(value) != value:
        raise error(f"{path}: must be an integer, got {value!r}")
    return int(value) if integer else float(value)


def positive(path: str, value, why: str = "", error: type[DocumentError] = DocumentError) -> float:
    """``value`` as a ``number`` > 0; else ``error`` naming ``path`` and the rule (followed by ``why``, e.g.
    " (Lemma 1)")."""
    x = number(path, value, error=error)
    if not x > 0:
        raise error(f"{path}: must be > 0{why}, got {exact(x)}")
    return x


def seed(path: str, value, high: int = MAX_SEED, error: type[DocumentError] = DocumentError) -> int:
    """``value`` as a seed: an integer (an integral float too) in [0, ``high``]; else ``error`` naming ``path``.
    ``high`` is ``MAX_SEED`` for a seed an FMU receives, ``MAX_SAMPLING_SEED`` for a campaign's sampling seed."""
    if (isinstance(value, bool) or not isinstance(value, (int, float))
            or not (isinstance(value, int) or value.is_integer()) or not 0 <= value <= high):
        why = " (the plant FMU's seed parameter is an FMI Integer)" if high == MAX_SEED else ""
        raise error(f"{path}: must be an integer in [0, 2**{high.bit_length()}){why}, got {show(value)}")
    return int(value)


def name(value, max_length: int, folder: str, error: type[DocumentError] = DocumentError) -> str:
    """The ``name`` of a document: 1 to ``max_length`` characters of ``NAME``, not '.' or '..', as it names the
    output folder ``folder``; else ``error``."""
    if not isinstance(value, str) or len(value) > max_length or not NAME.fullmatch(value) or value in (".", ".."):
        raise error(f"name: must be 1 to {max_length} letters, digits, '-', '_' or '.' (not '.' or '..'), as it "
                    f"names the output folder {folder}, got {show(value)}")
    return value


def d_max(path: str, value, error: type[DocumentError] = DocumentError) -> float:
    """``value`` as d_max: a number in the open interval ``D_MAX_BOUNDS``; else ``error`` naming ``path``."""
    bound = number(path, value, error=error)
    lower, upper = D_MAX_BOUNDS
    if not lower < bound < upper:
        raise error(f"{path}: must satisfy {lower:g} < d_max < {upper:g}, got {exact(bound)}")
    return bound


# ----------------------------------------------------------------------------------------------- files
def read_text(path: Path, what: str, error: type[DocumentError] = DocumentError, suffix: str = ".toml",
              format: str = "TOML", where: str = "") -> str:
    """The UTF-8 text of the ``what`` file ``path``, of at most ``MAX_FILE_BYTES``; every way the file can be unusable
    raises ``error`` naming it (after ``where``, the field that named it, if any).  A FIFO, socket or device is never
    opened (reading one would wait for a writer)."""
    try:
        if path.is_dir():
            raise error(f"{where}{path}: is a directory, not a {what} (give the path of a {suffix} file)")
        if not path.exists():
            raise error(f"{where}{what} not found: {path}")
        if not path.is_file():
            raise error(f"{where}{path}: is not a regular file (a FIFO, socket or device), so it cannot be a {what}")
        with path.open("rb") as f:
            raw = f.read(MAX_FILE_BYTES + 1)
    except DocumentError:
        raise
    except PermissionError:
        raise error(f"{where}{path}: cannot be read (permission denied)") from None
    except (OSError, ValueError) as exc:  # e.g. a name too long, or with a NUL byte
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        raise error(f"{where}{show(str(path))}: cannot be read as a {what} ({reason})") from None
    if len(raw) > MAX_FILE_BYTES:
        raise error(f"{where}{path}: is larger than {MAX_FILE_BYTES} bytes (MAX_FILE_BYTES), too large for a {what}")
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(f"{where}{path}: is not UTF-8 text (byte {raw[exc.start]:#04x} at offset {exc.start}), as "
                    f"{format} requires") from None


def parse_toml(text: str, where: str, error: type[DocumentError] = DocumentError) -> dict:
    """The table of the TOML ``text`` (of the file or field ``where``); text TOML refuses, or ``tomllib`` cannot
    hold, raises ``error`` naming ``where``."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{where}: not valid TOML ({exc})") from None
    except ValueError:  # int() refuses more than sys.get_int_max_str_digits() digits
        raise error(f"{where}: cannot be read as TOML (an integer has too many digits)") from None
    except RecursionError:
        raise error(f"{where}: cannot be read as TOML (arrays or tables nested too deeply)") from None


def read_toml(path: Path, what: str, error: type[DocumentError] = DocumentError) -> dict:
    """The table in the TOML ``what`` file ``path`` (``read_text``, then ``parse_toml``)."""
    return parse_toml(read_text(path, what, error), str(path), error)


# ----------------------------------------------------------------------------------------------- presets
def names_a_file(text: str, folder: Path | None = None) -> bool:
    """Whether ``text`` (non-empty) names a document file rather than a preset: it ends in .toml, holds a '/' or
    exists (relative to ``folder`` if given); a name the system cannot even look up (too long) is a file, so that
    reading it names the reason."""
    if text.endswith(".toml") or "/" in text:
        return True
    try:
        return (Path(text) if folder is None else folder / text).exists()
    except (OSError, ValueError):
        return True


def preset_or_path(text, presets: list[str], what: str, folder: Path | None = None,
                   error: type[DocumentError] = DocumentError) -> str | Path:
    """The document ``text`` names: a ``Path`` (``names_a_file``; relative to ``folder`` unless absolute) or the name
    of one of ``presets``; an empty text (``Path('')`` would be the working directory) and an unknown preset raise
    ``error``."""
    text = str(text)
    if not text:
        raise error(f"the {what} is empty (''); give a preset ({', '.join(presets)}) or a {what} TOML file")
    if names_a_file(text, folder):
        path = Path(text)
        return path if folder is None or path.is_absolute() else folder / path
    return preset(text, presets, what, error)


def preset(text: str, presets: list[str], what: str, error: type[DocumentError] = DocumentError) -> str:
    """``text`` if it is one of ``presets`` (the ``what`` documents shipped with the package), else ``error``."""
    if text not in presets:
        raise error(f"unknown {what} preset {show(text)}; available: {', '.join(presets)} (or give a {what} TOML "
                    f"file)")
    return text
