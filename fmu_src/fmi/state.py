"""The FMU state format: a versioned, checksummed JSON document, checked strictly on the way back in.

A state is plain data (numbers, strings, booleans, lists, tables; never an object of the host's choosing), so
nothing read from a blob can be taken for code, a type or a pointer.  Layout of a blob::

    offset  size  field
    0       8     magic b"UCFMUST\\0"
    8       4     format version, uint32 little-endian (FORMAT)
    12      8     payload length in bytes, uint64 little-endian
    20      32    SHA-256 of the payload
    52      n     payload: a UTF-8 JSON object with exactly the keys of PAYLOAD_KEYS

The payload names the model and the GUID of the FMU it was taken from, the instance's phase and times, every
variable of the model description and the model's internal state (``BaseSlave.internal_state()``).  ``decode``
checks the frame (magic, version, exact length, size limit, checksum, strict UTF-8 and JSON: no NaN or Infinity,
no duplicate keys) and the model name; the instance then checks the GUID, every variable's type and range, and
the internal state against its own as a template (``shape_problem``) before it applies anything.
"""
from __future__ import annotations

import hashlib
import json
import math
import struct
from pathlib import Path
from typing import Any, Optional
from xml.etree import ElementTree

from fmu_src.validation import FMI_INTEGER

__all__ = ["FORMAT", "HEADER_BYTES", "MAX_STATE_BYTES", "PAYLOAD_KEYS", "StateError", "encode", "decode", "plain",
           "shape_problem", "variable_problem", "read_guid"]

MAGIC = b"UCFMUST\0"
#: Version of the layout above; a blob of another version is refused.
FORMAT = 1
_HEADER = struct.Struct("<8sIQ32s")
#: Bytes before the payload.
HEADER_BYTES = _HEADER.size
#: Largest blob accepted (the product's states are a few kB; the MPC warm start of the longest horizon the
#: scenario allows is well below this).
MAX_STATE_BYTES = 16 * 1024 * 1024
PAYLOAD_KEYS = ("model", "guid", "phase", "time", "start_time", "stop_time", "variables", "internal")
#: Longest String variable value kept in a state.
MAX_STRING = 65536


class StateError(ValueError):
    """A blob or a state that cannot be this instance's; the message says why."""


def plain(value: Any, what: str, finite: bool = True) -> Any:
    """``value`` as plain JSON data (tuples become lists); raise StateError for anything else (numpy arrays,
    objects) and, if ``finite``, for NaN or infinities (a template of the shape may hold them)."""
    try:
        return json.loads(json.dumps(value, allow_nan=not finite))
    except (TypeError, ValueError) as exc:
        raise StateError(f"{what} must be plain finite JSON data (numbers, strings, lists, tables): {exc}") from None


def encode(payload: dict) -> bytes:
    """The blob of ``payload`` (a dict with the PAYLOAD_KEYS)."""
    data = json.dumps(payload, allow_nan=False, separators=(",", ":")).encode("utf-8")
    if len(data) > MAX_STATE_BYTES:
        raise StateError(f"the state takes {len(data)} bytes, more than the {MAX_STATE_BYTES} allowed")
    return _HEADER.pack(MAGIC, FORMAT, len(data), hashlib.sha256(data).digest()) + data


def _no_duplicates(pairs):
    table = {}
    for key, value in pairs:
        if key in table:
            raise StateError(f"duplicate key {key!r}")
        table[key] = value
    return table


def _no_constants(name):
    raise StateError(f"{name} is not a number a state may hold")


def decode(blob: Any, model: str) -> dict:
    """The payload of ``blob`` after checking its frame and its model name; raise StateError otherwise."""
    if not isinstance(blob, (bytes, bytearray)):
        raise StateError("not an FMU state of this product")
    blob = bytes(blob)
    if len(blob) < _HEADER.size:
        raise StateError(f"truncated: {len(blob)} bytes, the header alone takes {_HEADER.size}")
    magic, version, length, digest = _HEADER.unpack_from(blob)
    if magic != MAGIC:
        raise StateError("not an FMU state of this product (wrong magic number)")
    if version != FORMAT:
        raise StateError(f"state format {version} is not supported (this FMU reads format {FORMAT})")
    if len(blob) > MAX_STATE_BYTES + _HEADER.size:
        raise StateError(f"{len(blob)} bytes, more than the {MAX_STATE_BYTES} allowed")
    if length != len(blob) - _HEADER.size:
        raise StateError(f"the header announces {length} bytes of payload, the blob holds {len(blob) - _HEADER.size}")
    data = blob[_HEADER.size:]
    if hashlib.sha256(data).digest() != digest:
        raise StateError("checksum mismatch: the state is corrupt")
    try:
        payload = json.loads(data.decode("utf-8"), object_pairs_hook=_no_duplicates, parse_constant=_no_constants)
    except StateError:
        raise
    except (UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise StateError(f"the payload is not valid JSON: {exc}") from None
    if not isinstance(payload, dict) or set(payload) != set(PAYLOAD_KEYS):
        raise StateError(f"the payload must be a table with exactly the keys {', '.join(PAYLOAD_KEYS)}")
    if payload["model"] != model:
        raise StateError(f"the state belongs to model {payload['model']!r}, not {model!r}")
    if not isinstance(payload["guid"], str):
        raise StateError("the GUID must be a string")
    return payload


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def shape_problem(value: Any, template: Any, path: str) -> Optional[str]:
    """Why ``value`` does not have the shape of ``template`` (same table keys, same list lengths, the same
    scalar types, where an integer may stand for a float; finite numbers), or None."""
    if isinstance(template, dict):
        if not isinstance(value, dict):
            return f"{path} must be a table"
        if set(value) != set(template):
            missing, extra = sorted(set(template) - set(value)), sorted(set(value) - set(template))
            return f"{path}: keys differ (missing {missing}, unexpected {extra})"
        for key in template:
            problem = shape_problem(value[key], template[key], f"{path}.{key}")
            if problem:
                return problem
        return None
    if isinstance(template, list):
        if not isinstance(value, list):
            return f"{path} must be a list"
        if len(value) != len(template):
            return f"{path} must have {len(template)} entries, not {len(value)}"
        for k, (item, like) in enumerate(zip(value, template)):
            problem = shape_problem(item, like, f"{path}[{k}]")
            if problem:
                return problem
        return None
    if isinstance(template, bool) or template is None or isinstance(template, str):
        if type(value) is not type(template):
            return f"{path} must be {type(template).__name__}, not {type(value).__name__}"
        return None
    if isinstance(template, int):
        if isinstance(value, bool) or not isinstance(value, int):
            return f"{path} must be an integer"
        return None
    if not _is_number(value) or not math.isfinite(value):
        return f"{path} must be a finite number"
    return None


def variable_problem(var: Any, value: Any) -> Optional[str]:
    """Why ``value`` cannot be the value of variable ``var`` (a ``Var``), or None."""
    where = f"variable {var.name!r}"
    if var.type == "Real":
        if not _is_number(value) or not math.isfinite(value):
            return f"{where} must be a finite number, not {value!r}"
        if var.causality == "input" and ((var.min is not None and value < var.min)
                                         or (var.max is not None and value > var.max)):
            return f"{where} = {value} lies outside [{var.min}, {var.max}]"
    elif var.type == "Integer":
        if isinstance(value, bool) or not isinstance(value, int) or not FMI_INTEGER[0] <= value <= FMI_INTEGER[1]:
            return f"{where} must be a 32-bit integer, not {value!r}"
    elif var.type == "Boolean":
        if not isinstance(value, bool):
            return f"{where} must be true or false, not {value!r}"
    elif not isinstance(value, str) or len(value) > MAX_STRING:
        return f"{where} must be a string of at most {MAX_STRING} characters"
    return None


def read_guid(resources: Optional[str]) -> str:
    """The ``guid`` attribute of the modelDescription.xml beside the ``resources`` folder, or "" if unreadable."""
    if not resources:
        return ""
    try:
        for _, element in ElementTree.iterparse(Path(resources).parent / "modelDescription.xml", events=("start",)):
            return element.get("guid", "")
    except (OSError, ElementTree.ParseError):
        pass
    return ""
