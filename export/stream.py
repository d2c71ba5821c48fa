"""Stream joint-command rows to a robot controller over TCP, at the real update period.

``contrack stream`` connects to the controller (``--host``/``--port``) and sends newline-delimited JSON:

1. a header: ``{"protocol": "contrack-stream/1", "period_s": 0.15, "rows": K,
   "arms": [{"side": "left", "joints": ["joint1", ..., "left_hand_pinky_joint2"]}, ...]}``
2. one line per row, sent every ``period_s`` seconds (monotonic clock):
   ``{"k": 0, "t": 0.0, "q": {"left": [19 radians], "right": [...]}}``
3. a trailer: ``{"end": true, "rows": K}``.

Rows are exactly those of ``contrack export-real`` (resampled, clamped, limit-checked), so what is
streamed is what the CSVs hold. Loopback is the default host.
"""

from __future__ import annotations

import json
import socket
import time
from collections.abc import Iterator

import numpy as np

from contrack.core.errors import UserError
from contrack.robot.spec import Side, urdf_joint_names

PROTOCOL = "contrack-stream/1"


def stream_lines(times: np.ndarray, rows: np.ndarray, sides: list[Side], period_s: float) -> Iterator[str]:
    """The protocol's lines (without pacing), header first and trailer last."""
    header = {
        "protocol": PROTOCOL,
        "period_s": period_s,
        "rows": int(len(times)),
        "arms": [{"side": s, "joints": urdf_joint_names(s)} for s in sides],
    }
    yield json.dumps(header)
    for k, (t, q) in enumerate(zip(times, rows)):
        yield json.dumps({"k": k, "t": round(float(t), 6), "q": {s: [round(float(v), 6) for v in q[h]] for h, s in enumerate(sides)}})
    yield json.dumps({"end": True, "rows": int(len(times))})


def send_rows(
    times: np.ndarray,
    rows: np.ndarray,
    sides: list[Side],
    period_s: float,
    host: str = "127.0.0.1",
    port: int = 5555,
    connect_timeout_s: float = 5.0,
) -> int:
    """Connect to ``host:port`` and send every row at the real period. Returns the number of rows sent."""
    try:
        sock = socket.create_connection((host, port), timeout=connect_timeout_s)
    except OSError as exc:
        raise UserError(f"stream: cannot connect to {host}:{port} ({exc}) (expected a controller listening there)") from exc
    sent = 0
    with sock:
        lines = stream_lines(times, rows, sides, period_s)
        sock.sendall((next(lines) + "\n").encode())
        start = time.monotonic()
        for line in lines:
            if line.startswith('{"end"'):
                sock.sendall((line + "\n").encode())
                break
            due = start + sent * period_s
            delay = due - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            sock.sendall((line + "\n").encode())
            sent += 1
    return sent
