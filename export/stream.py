"""Stream joint-command rows to a robot controller over TCP, at the real update period.

``contrack stream`` connects to the controller (``--host``/``--port``) and sends newline-delimited JSON:

1. a header: ``{"protocol": "contrack-stream/1", "period_s": 0.15, "rows": K,
   "arms": [{"side": "left", "joints": ["joint1", ..., "left_hand_pinky_joint2"]}, ...]}``
2. one line per row, sent every ``period_s`` seconds (monotonic clock):
   ``{"k": 0, "t": 0.0, "q": {"left": [19 radians], "right": [...]}}``
3. a trailer: ``{"end": true, "rows": K}``.

Rows are exactly those of ``contrack export-real`` (resampled, clamped, limit-checked), so what is
streamed is what the CSVs hold. Loopback is the default host.

A connection the controller closes mid-stream ends the command with one line (rows sent, last time
stamp). With ``--reconnect S`` the stream instead waits up to S seconds for the controller to accept a
new connection, then sends a header with ``"resume_from": k`` and continues at row k, the last row sent
before the drop (sent again, since it may not have arrived); rows keep their ``k`` and ``t``, so a
controller can see where the motion resumes.
"""

from __future__ import annotations

import json
import select
import socket
import time
from collections.abc import Callable, Iterator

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
        yield json.dumps(
            {"k": k, "t": round(float(t), 6), "q": {s: [round(float(v), 6) for v in q[h]] for h, s in enumerate(sides)}}
        )
    yield json.dumps({"end": True, "rows": int(len(times))})


def _peer_closed(sock: socket.socket) -> bool:
    """True when the controller has closed (or reset) the connection; anything it sent is read and ignored."""
    try:
        while select.select([sock], [], [], 0)[0]:
            if not sock.recv(65536):
                return True
    except OSError:
        return True
    return False


def _connect(host: str, port: int, timeout_s: float) -> socket.socket:
    try:
        return socket.create_connection((host, port), timeout=timeout_s)
    except OSError as exc:
        raise UserError(
            f"stream: cannot connect to {host}:{port} ({exc}) (expected a controller listening there)"
        ) from exc


def _reconnect(host: str, port: int, wait_s: float, connect_timeout_s: float) -> socket.socket | None:
    """A new connection to ``host:port``, retried every 0.5 s for up to ``wait_s`` seconds; None if none."""
    deadline = time.monotonic() + wait_s
    while True:
        try:
            return socket.create_connection((host, port), timeout=connect_timeout_s)
        except OSError:
            if time.monotonic() + 0.5 > deadline:
                return None
            time.sleep(0.5)


def send_rows(
    times: np.ndarray,
    rows: np.ndarray,
    sides: list[Side],
    period_s: float,
    host: str = "127.0.0.1",
    port: int = 5555,
    connect_timeout_s: float = 5.0,
    reconnect_s: float | None = None,
    log: Callable[[str], None] = lambda line: None,
) -> int:
    """Connect to ``host:port`` and send every row at the real period. Returns the number of rows sent.

    A connection the controller closes (or resets, or stops reading for ``connect_timeout_s``) before the
    trailer is a :class:`UserError` naming the rows sent and the last time stamp, unless ``reconnect_s``
    is given: then the stream waits up to that long for the controller to accept a new connection and
    resumes there with a new header (``"resume_from": k``) and row k, the last row sent before the drop
    (sent again: it may not have arrived); rows keep their ``k`` and ``t``.
    """
    lines = list(stream_lines(times, rows, sides, period_s))
    header, body, trailer = json.loads(lines[0]), lines[1:-1], lines[-1]
    total = len(body)
    sock = _connect(host, port, connect_timeout_s)
    sent = 0  # rows handed to the connection (the last one may not have arrived when it dropped)
    k = 0  # next row to send
    first = True
    try:
        while True:
            try:
                sock.sendall((json.dumps(header if first else {**header, "resume_from": k}) + "\n").encode())
                start, start_k = time.monotonic(), k
                while k < total:
                    delay = start + (k - start_k) * period_s - time.monotonic()
                    if delay > 0:
                        time.sleep(delay)
                    if _peer_closed(sock):
                        raise ConnectionResetError("closed by the controller")
                    sock.sendall((body[k] + "\n").encode())
                    k += 1
                    sent += 1
                sock.sendall((trailer + "\n").encode())
                return sent
            except OSError as exc:
                last = f"last t = {float(times[k - 1]):.3f} s" if k else "no row sent"
                what = f"stream: the connection to {host}:{port} was lost ({exc}) after {k} of {total} rows ({last})"
                sock.close()
                if reconnect_s is None:
                    raise UserError(what + "; use --reconnect to wait for the controller and resume") from None
                log(f"{what}; waiting up to {reconnect_s:g} s for the controller to accept a new connection ...")
                new = _reconnect(host, port, reconnect_s, connect_timeout_s)
                if new is None:
                    raise UserError(f"{what}; no new connection within {reconnect_s:g} s") from None
                sock, first, k = new, False, max(k - 1, 0)
                log(f"stream: reconnected to {host}:{port}, resuming at row {k}")
    finally:
        sock.close()
