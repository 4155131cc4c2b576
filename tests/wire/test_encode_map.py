"""``wire.encode_map``: a map spliced from encoded values is the map ``encode`` gives."""

from __future__ import annotations

import numpy as np

from frisch import wire


def test_spliced_map_has_the_bytes_of_the_encoded_map():
    body = {"count": 3, "v": wire.VERSION, "é" * 40: [1.5, None], "x" * 300: {"a": True},
            "": "empty key", 7: "an int key", "rows": np.arange(3.0)}
    spliced = wire.encode_map([(k, wire.encode(v)) for k, v in body.items()])
    assert spliced == wire.encode(body)
    assert wire.decode(spliced)[7] == "an int key"
