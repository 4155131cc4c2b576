"""One publisher process of ``frisch loadgen``.

Started by :class:`frisch.clients.loadgen.LoadGen` with multiprocessing (spawn). It opens its
own zenoh session, declares one ``CongestionControl.BLOCK`` publisher per
session it feeds, and publishes sequence-numbered batches of the kind's own
synthetic data (``estimators.get(kind).simulate``: the BBRF model for static
kinds, a stable ARX system with noisy input and output for dynamic kinds).

Protocol on the pipe (every wait bounded)::

    child  -> ("ready", info) | ("error", text)
    parent -> ("go", t_start, deadline)       # time.monotonic() values
    child  -> ("done", result) | ("error", text)
    parent -> ("close",)                      # only after the daemon drained:
                                              # closing earlier drops data in flight
"""

from __future__ import annotations

import struct
import time
from typing import Any

import msgpack
import numpy as np
import zenoh

from frisch import wire

from ._stats import Decimator
from ._workers import open_session, worker_reporting

_SEQ = struct.Struct(">Q")
BURST = 256                 # messages between two clock reads when unpaced
PACE_TICK = 0.001           # seconds: the pacing granularity of --rate
MATCH_TIMEOUT = 10.0        # seconds to wait for a subscriber to match every publisher


class PayloadRing:
    """Precomputed samples messages; only ``seq`` changes per message.

    Each of ``K`` data chunks is encoded once as the msgpack map
    ``{v, pub, shape, data, seq}`` up to the seq value; a message is that
    prefix plus seq as a msgpack uint64. The result decodes with
    :func:`wire.decode_samples` exactly like :func:`wire.encode_samples` output.
    """

    def __init__(self, data: np.ndarray, rows: int, pub: str) -> None:
        data = np.ascontiguousarray(data, dtype="<f8")
        if data.ndim != 2 or data.shape[0] < rows:
            raise ValueError(f"need at least {rows} rows of 2-D data, got {data.shape}")
        k = data.shape[0] // rows
        pack = msgpack.packb
        head = (b"\x85" + pack("v") + pack(wire.VERSION) + pack("pub") + pack(pub)
                + pack("shape") + pack([rows, int(data.shape[1])]) + pack("data"))
        tail = pack("seq") + b"\xcf"
        self.prefixes = [head + pack(data[i * rows:(i + 1) * rows].tobytes(), use_bin_type=True)
                         + tail for i in range(k)]
        self.rows = rows
        self.payload_bytes = len(self.prefixes[0]) + 8

    def message(self, slot: int, seq: int) -> bytes:
        return self.prefixes[slot % len(self.prefixes)] + _SEQ.pack(seq)


def ring_rows(rows: int) -> int:
    """Rows of synthetic data per publisher: a few thousand, whole messages."""
    chunks = max(8, min(1024, -(-8192 // max(rows, 1))))
    return chunks * rows


def make_data(kind: str, config: dict[str, Any], n_rows: int, seed: int) -> np.ndarray:
    from frisch import estimators

    rng = np.random.default_rng(seed)
    data = np.asarray(estimators.get(kind).simulate(dict(config), n_rows, rng), dtype=np.float64)
    if data.ndim == 1:
        data = data.reshape(-1, 1)
    return data


def run_loop(pubs: list[Any], ring: PayloadRing, seqs: list[int], *, rate: float, t0: float,
             deadline: float, max_messages: int, progress: Any, slot: int,
             recorder: Decimator, names_index: list[int]) -> tuple[int, float, float]:
    """Publish round-robin over ``pubs`` until ``deadline`` or ``max_messages``.

    ``rate`` is messages/s for this process (0: as fast as BLOCK allows).
    Records ``(session index, seq_end, t_put)`` for the first message of each
    burst into ``recorder``. Returns ``(messages, t_first_put, t_last_put)``.
    """
    n = len(pubs)
    rows = ring.rows
    prefixes = ring.prefixes
    k = len(prefixes)
    pack = _SEQ.pack
    mono = time.monotonic
    sleep = time.sleep
    sent = 0
    j = 0
    t_first = 0.0
    now = mono()
    while now < t0:
        sleep(min(t0 - now, 0.01))
        now = mono()
    while True:
        now = mono()
        if now >= deadline or sent >= max_messages:
            break
        if rate > 0:
            due = int((now - t0) * rate) + 1 - sent
            if due <= 0:
                # ahead of schedule: sleep at least PACE_TICK, then send what fell due as
                # one burst (fine-grained sleeps cost more CPU than the puts themselves)
                sleep(max(PACE_TICK, min((sent - (now - t0) * rate) / rate, 0.01)))
                continue
            burst = min(due, BURST, max_messages - sent)
        else:
            burst = min(BURST, max_messages - sent)
        if not t_first:
            t_first = now
        if recorder.offer():
            recorder.add((names_index[j], seqs[j] + rows, now))
        for _ in range(burst):
            s = seqs[j]
            pubs[j].put(prefixes[(s // rows + j) % k] + pack(s))
            seqs[j] = s + rows
            j += 1
            if j == n:
                j = 0
        sent += burst
        if progress is not None:
            progress[slot] = sent
    return sent, t_first or now, mono()


def publisher_main(conn: Any, spec: dict[str, Any], progress: Any = None, slot: int = 0) -> None:
    """Entry point of a publisher process (see the module docstring)."""
    with worker_reporting(conn) as closing:
        names: list[str] = spec["names"]
        rows = int(spec["rows"])
        data = spec.get("data")
        if data is None:
            data = make_data(spec["kind"], spec["config"], ring_rows(rows), int(spec["seed"]))
        ring = PayloadRing(data, rows, spec["pub_id"])
        session = open_session(spec)
        closing.append(session)
        pubs = [session.declare_publisher(wire.channel_key(spec["prefix"], name, "samples"),
                                          congestion_control=zenoh.CongestionControl.BLOCK)
                for name in names]
        # a put before the subscriber's declaration reached us would go nowhere
        wait_until = time.monotonic() + MATCH_TIMEOUT
        pending = list(pubs)
        while pending and time.monotonic() < wait_until:
            pending = [p for p in pending if not p.matching_status.matching]
            if pending:
                time.sleep(0.01)
        conn.send(("ready", {"publishers": len(pubs), "unmatched": len(pending),
                             "payload_bytes": ring.payload_bytes}))
        if not conn.poll(float(spec.get("go_timeout", 120.0))):
            raise TimeoutError("no go from the load generator")
        msg = conn.recv()
        if msg[0] != "go":
            return
        _, t0, deadline = msg
        seqs = [0] * len(pubs)
        recorder = Decimator(int(spec.get("record_cap", 50_000)))
        cpu0 = time.process_time()
        sent, t_first, t_last = run_loop(
            pubs, ring, seqs, rate=float(spec["rate"]), t0=t0, deadline=deadline,
            max_messages=int(spec["max_messages"]), progress=progress, slot=slot,
            recorder=recorder, names_index=list(range(len(names))))
        cpu = time.process_time() - cpu0
        conn.send(("done", {
            "pub_id": spec["pub_id"], "names": names, "sent_messages": sent,
            "sent_rows": seqs, "t_first": t_first, "t_last": t_last, "cpu_seconds": cpu,
            "records": [(names[i], se, t) for i, se, t in recorder.items],
            "payload_bytes": ring.payload_bytes,
        }))
        # keep the session open until the parent has seen every row arrive
        if conn.poll(float(spec.get("close_timeout", 300.0))):
            conn.recv()
