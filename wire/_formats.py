"""Reply formats and zenoh encodings: msgpack (default, fast) or JSON (``?format=json``).

Every payload the daemon sends carries its zenoh ``Encoding`` so that a generic
tool can tell what it got: :data:`MSGPACK_ENCODING` (``application/msgpack``
with the schema ``frisch/v1``, the wire version) or :data:`JSON_ENCODING`. The
body is the same map in both; in JSON a number that is not finite becomes
``null`` (estimates never serve one: they flag it) and numpy values become
plain numbers and lists.

>>> encode_json({"a": 1.5, "b": [float("nan"), 2]})
b'{"a":1.5,"b":[null,2]}'
>>> reply_format({"format": "json"}), reply_format({})
('json', 'msgpack')
>>> selector_arguments({"kind": "bbrf", "n": "3", "robust": "true", "note": "x y"})
{'kind': 'bbrf', 'n': 3, 'robust': True, 'note': 'x y'}
"""

from __future__ import annotations

import base64
import json
import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from .codec import VERSION, WireError

#: zenoh encoding of every msgpack payload the daemon sends (schema = wire version).
MSGPACK_ENCODING = f"application/msgpack;frisch/v{VERSION}"
#: zenoh encoding of JSON payloads (``?format=json`` replies, ``@estimate/json``).
JSON_ENCODING = "application/json"
FORMATS = ("msgpack", "json")
#: selector parameters that steer a reply and are never lifecycle arguments
REPLY_PARAMETERS = ("format", "history", "max_age")


def _plain(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _plain(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        x = float(obj)
        return x if math.isfinite(x) else None
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, (bytes, bytearray, memoryview)):
        return base64.b64encode(bytes(obj)).decode("ascii")
    return obj


def encode_json(obj: Any) -> bytes:
    """``obj`` as compact UTF-8 JSON (non-finite floats -> ``null``, bytes -> base64)."""
    return json.dumps(_plain(obj), separators=(",", ":"), allow_nan=False).encode("utf-8")


def reply_format(params: Mapping[str, str]) -> str:
    """The ``format`` selector parameter: ``msgpack`` (default) or ``json``."""
    fmt = params.get("format") or "msgpack"
    if fmt not in FORMATS:
        raise WireError("bad_parameter", f"format must be one of {', '.join(FORMATS)}, "
                                         f"got {fmt!r}")
    return fmt


def _value(text: str) -> Any:
    try:
        return json.loads(text, parse_constant=lambda name: name)
    except ValueError:
        return text


def selector_arguments(params: Mapping[str, str]) -> dict[str, Any]:
    """Lifecycle arguments given as selector parameters (``@create?kind=bbrf;n=3``).

    Each value is parsed as JSON where it parses (``3`` -> 3, ``true`` -> True,
    ``[1,2]`` -> a list) and kept as a string otherwise; the reply-steering
    parameters (:data:`REPLY_PARAMETERS`) are left out.
    """
    return {k: _value(v) for k, v in params.items() if k not in REPLY_PARAMETERS}
