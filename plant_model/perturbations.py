"""Multiplicative input perturbations d_i(t) of eq. (1).

Every profile is a small immutable object: ``profile(t)`` evaluates it, ``bounds()`` returns the exact
interval it spans, ``to_dict()``/``perturbation_from_dict()`` round-trip it through TOML, JSON and FMU
parameters.  ``check_admissible`` enforces the paper's standing assumption -1 < d_i(t) <= d_max < 1.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass


def _finite(name: str, value: float) -> float:
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    return value


@dataclass(frozen=True)
class Constant:
    """d(t) = value."""

    value: float

    def __call__(self, t: float) -> float:
        return self.value

    def bounds(self) -> tuple[float, float]:
        return (self.value, self.value)

    def to_dict(self) -> dict:
        return {"kind": "constant", "value": self.value}


@dataclass(frozen=True)
class Sinusoid:
    """d(t) = offset + amplitude * sin(frequency * t + phase); the paper uses d1 = 0.5 + 0.1 s(3t), d2 = 0.5 + 0.1 c(t)."""

    offset: float
    amplitude: float
    frequency: float
    phase: float = 0.0

    def __call__(self, t: float) -> float:
        return self.offset + self.amplitude * math.sin(self.frequency * t + self.phase)

    def bounds(self) -> tuple[float, float]:
        if self.frequency == 0.0:
            value = self.offset + self.amplitude * math.sin(self.phase)
            return (value, value)
        return (self.offset - abs(self.amplitude), self.offset + abs(self.amplitude))

    def to_dict(self) -> dict:
        return {
            "kind": "sinusoid",
            "offset": self.offset,
            "amplitude": self.amplitude,
            "frequency": self.frequency,
            "phase": self.phase,
        }


_MASK = (1 << 64) - 1
#: SplitMix64's increment (2^64 / golden ratio, odd)
_GAMMA = 0x9E3779B97F4A7C15


def _finalise(z: int) -> int:
    """SplitMix64's output function of a 64-bit state."""
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _MASK
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _MASK
    return z ^ (z >> 31)


@functools.lru_cache(maxsize=64)
def _uniform(seed: int, k: int) -> float:
    """The k-th uniform draw in [0, 1) of a seeded stream, a pure function of (seed, k).

    The k-th output of a SplitMix64 stream whose start state is the first SplitMix64 output of ``seed``, all
    arithmetic modulo 2^64 (negative seeds and k taken modulo 2^64), its top 53 bits scaled by 2^-53:
    u = (f(f(seed + g) + (k + 1) g) >> 11) 2^-53, f the output function, g = 0x9E3779B97F4A7C15.  The native plant
    (fmu_src/native/plant.c) computes the same numbers.
    """
    start = _finalise((int(seed) + _GAMMA) & _MASK)
    return (_finalise((start + (int(k) + 1) * _GAMMA) & _MASK) >> 11) * 2.0 ** -53


@dataclass(frozen=True)
class PiecewiseConstantRandom:
    """Piecewise-constant d(t): a new value uniform in [low, high] every ``hold`` seconds, drawn from ``seed``.

    The value on [k hold, (k+1) hold) depends only on (seed, k), so the profile is a pure function of t:
    FMU state save/restore and rollback need no extra state for it.
    """

    low: float
    high: float
    hold: float
    seed: int = 0

    def __call__(self, t: float) -> float:
        k = max(0, int(math.floor(t / self.hold)))
        return self.low + (self.high - self.low) * _uniform(self.seed, k)

    def bounds(self) -> tuple[float, float]:
        return (self.low, self.high)

    def to_dict(self) -> dict:
        return {"kind": "piecewise_random", "low": self.low, "high": self.high, "hold": self.hold, "seed": self.seed}


Perturbation = Constant | Sinusoid | PiecewiseConstantRandom

_FIELDS = {
    "constant": (Constant, ("value",), ()),
    "sinusoid": (Sinusoid, ("offset", "amplitude", "frequency"), ("phase",)),
    "piecewise_random": (PiecewiseConstantRandom, ("low", "high", "hold"), ("seed",)),
}


def perturbation_from_dict(data: dict, name: str = "perturbation") -> Perturbation:
    """Build a profile from ``{"kind": ..., <fields>}``; unknown kinds or keys raise ``ValueError`` naming them."""
    if not isinstance(data, dict) or "kind" not in data:
        raise ValueError(f"{name}: expected a table with a 'kind' key ({', '.join(_FIELDS)})")
    kind = data["kind"]
    if kind not in _FIELDS:
        raise ValueError(f"{name}.kind: unknown perturbation kind {kind!r}; expected one of {', '.join(_FIELDS)}")
    cls, required, optional = _FIELDS[kind]
    unknown = set(data) - {"kind", *required, *optional}
    if unknown:
        raise ValueError(f"{name}: unknown key(s) {', '.join(sorted(unknown))} for kind {kind!r}")
    missing = [k for k in required if k not in data]
    if missing:
        raise ValueError(f"{name}: missing key(s) {', '.join(missing)} for kind {kind!r}")
    kwargs = {}
    for key in (*required, *optional):
        if key in data:
            if key == "seed":
                if isinstance(data[key], bool) or int(data[key]) != data[key]:
                    raise ValueError(f"{name}.seed must be an integer, got {data[key]!r}")
                kwargs[key] = int(data[key])
            else:
                kwargs[key] = _finite(f"{name}.{key}", data[key])
    profile = cls(**kwargs)
    if kind == "piecewise_random":
        if profile.hold <= 0.0:
            raise ValueError(f"{name}.hold must be > 0, got {profile.hold}")
        if profile.low > profile.high:
            raise ValueError(f"{name}: low ({profile.low}) must not exceed high ({profile.high})")
    return profile


def check_admissible(profile: Perturbation, d_max: float, name: str) -> None:
    """Raise ``ValueError`` unless -1 < d(t) <= d_max for all t (the assumption below eq. (1))."""
    lo, hi = profile.bounds()
    if lo <= -1.0:
        raise ValueError(f"{name} can reach {lo:g}: the perturbation must stay > -1 (it would reverse the input)")
    if hi > d_max + 1e-12:
        raise ValueError(f"{name} can reach {hi:g}, above d_max = {d_max:g}")
