"""SimulatedNetFt: a Net F/T on 127.0.0.1 - RDT over UDP and the calibration exchange over TCP.

It streams records of a wrench source (a callable of the sensor time, N and N m in the sensor frame) plus
the sensor's own bias (an offset), drift (offset growing linearly in time) and Gaussian noise, converted to
counts with its calibration, at ``rate_hz`` (>= 125 Hz), to whoever asked (command 0x0002). It answers the
software-bias command (0x0042: subtract the current reading from the following ones) and stop (0x0000).
Malformed requests are counted and ignored. For tests it can drop and reorder records by rdt_sequence.

Run it in a thread (:meth:`start`, real time), or call :meth:`step` to handle pending requests and emit the
records due in ``dt`` of sensor time without threads (reproducible co-simulation).
"""

from __future__ import annotations

import functools
import math
import select
import socket
import threading
import time
from collections.abc import Callable, Iterable

import numpy as np
from numpy.typing import NDArray

from rig._periodic import BackgroundLoop
from rig.ft_sensor.rdt import (
    CMD_SET_SOFTWARE_BIAS,
    CMD_START_BUFFERED,
    CMD_START_REALTIME,
    CMD_STOP_STREAMING,
    Calibration,
    RdtDecodeError,
    RecordPacker,
    decode_request,
    encode_calibration_response,
    is_calibration_request,
)

DEFAULT_CALIBRATION = Calibration()
WrenchSource = Callable[[float], NDArray[np.float64]]
MAX_REQUESTS_PER_STEP = 64
#: Status word of a record whose load was not finite (the twin's stand-in for the Net F/T's error bits).
STATUS_SOURCE_FAULT = 0x80000000
DEFAULT_BIAS = np.array([1.5, -0.8, 3.2, 0.05, -0.03, 0.02])  # a plausible unloaded offset, N and N m
#: Records whose noise is drawn at once: the generator fills a block in order, so the numbers are those of
#: one draw of 6 per record (the same stream), at a fraction of numpy's per-call cost.
NOISE_BLOCK_RECORDS = 256
_FLOAT64 = np.dtype(np.float64)  # numpy's one native float64 dtype (others take the checked path)


def _vector6(name: str, value: Iterable[float] | float) -> NDArray[np.float64]:
    out = np.broadcast_to(np.asarray(value, dtype=float), (6,)).copy()
    if not np.all(np.isfinite(out)):
        raise ValueError(f"{name} must be finite")
    return out


class _ReadinessCheck:
    """Which of a UDP and a TCP socket have something to read, without blocking: one poll(2) (select(2)
    where there is no poll)."""

    def __init__(self, udp: socket.socket, tcp: socket.socket) -> None:
        self.udp, self.tcp = udp, tcp
        self._poll = select.poll() if hasattr(select, "poll") else None
        #: Anything waiting on either (truthy)? The step's question, asked every record: poll(2) called
        #: straight from C where there is poll; the answer of __call__ (which is asked next) otherwise.
        self.any: Callable[[], object] = self._any_selected
        if self._poll is not None:
            self._poll.register(udp, select.POLLIN)
            self._poll.register(tcp, select.POLLIN)
            self.any = functools.partial(self._poll.poll, 0)

    def _any_selected(self) -> bool:
        return any(self())

    def __call__(self) -> tuple[bool, bool]:
        if self._poll is None:
            readable = select.select([self.udp, self.tcp], [], [], 0.0)[0]
            return self.udp in readable, self.tcp in readable
        events = self._poll.poll(0)
        if not events:
            return False, False
        ready = {fd for fd, _ in events}
        return self.udp.fileno() in ready, self.tcp.fileno() in ready


class SimulatedNetFt:
    """A simulated Net F/T server bound to 127.0.0.1 (ephemeral ports by default)."""

    def __init__(
        self,
        wrench_source: WrenchSource | None = None,
        rate_hz: float = 500.0,
        bias: Iterable[float] = DEFAULT_BIAS,
        drift_per_s: Iterable[float] | float = 0.0,
        noise_std: Iterable[float] | float = (0.02, 0.02, 0.02, 0.0005, 0.0005, 0.0005),
        calibration: Calibration = DEFAULT_CALIBRATION,
        seed: int = 0,
        host: str = "127.0.0.1",
        port: int = 0,
        calibration_port: int = 0,
        drop_sequences: Iterable[int] = (),
        delay_sequences: Iterable[int] = (),
    ) -> None:
        if not np.isfinite(rate_hz) or rate_hz < 125.0:
            raise ValueError(f"rate_hz must be >= 125 (the arm's rate), got {rate_hz!r}")
        self.wrench = np.zeros(6)
        self.wrench_source: WrenchSource = wrench_source or (lambda t: self.wrench)
        self.rate_hz = float(rate_hz)
        self.bias_offset = _vector6("bias", bias)
        self.drift_per_s = _vector6("drift_per_s", drift_per_s)
        self.noise_std = _vector6("noise_std", noise_std)
        if np.any(self.noise_std < 0.0):
            raise ValueError("noise_std must be >= 0")
        self._bias = tuple(self.bias_offset.tolist())
        self._drift = tuple(self.drift_per_s.tolist())
        self._noise_std_array = self.noise_std.copy()  # as at construction (noise_std may be rebound)
        self.calibration = calibration
        self._packer = RecordPacker(calibration)
        self.rng = np.random.default_rng(seed)
        self._noise: list[list[float]] = []  # records' noise drawn ahead from rng (normals x noise_std)
        self._noise_at = 0  # the next record's in _noise
        self._noise_rng = self.rng  # the generator they were drawn from
        self.drop_sequences = frozenset(drop_sequences)
        self.delay_sequences = frozenset(delay_sequences)  # sent after the record that follows them
        self.udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.udp.bind((host, port))
        self.udp.setblocking(False)
        self.tcp = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.tcp.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.tcp.bind((host, calibration_port))
        self.tcp.listen(4)
        self.tcp.setblocking(False)
        self._readable = _ReadinessCheck(self.udp, self.tcp)
        self.port = self.udp.getsockname()[1]
        self.calibration_port = self.tcp.getsockname()[1]
        self.time_ns = 0  # sensor time; record k is sampled at round(k * 1e9 / rate_hz) ns
        self._next_record = 0
        self._next_record_ns = 0  # when record _next_record is sampled: round(_next_record * 1e9 / rate_hz)
        self._rdt_sequence = 0
        self._ft_sequence = 0
        self._tare = [0.0] * 6
        self._last_raw = list(self._bias)
        self._client: tuple[str, int] | None = None
        self._remaining: int | None = None  # records left of a finite request; None = until stopped
        self._held: bytes | None = None
        self.malformed_requests = 0
        self.records_sent = 0
        self._lock = threading.RLock()
        self._background = BackgroundLoop("netft-sim", self._serve)

    @property
    def streaming(self) -> bool:
        """Whether a client asked for records and has not stopped them."""
        return self._client is not None

    def raw_reading(self, t: float) -> NDArray[np.float64]:
        """The transducer at sensor time ``t`` before the software bias: load + bias + drift + noise.

        Raises ValueError if the wrench source gives something other than 6 finite numbers."""
        return np.array(self._raw_floats(t))

    def _raw_floats(self, t: float) -> list[float]:
        # raw_reading on floats (a record per tick: numpy's per-call cost on 6-vectors was most of it), the
        # same operations in the same order as the numpy expression, so the same numbers
        load = self.wrench_source(t)
        if type(load) is np.ndarray and load.dtype is _FLOAT64 and load.shape == (6,):
            values = load.tolist()
            # a sum is finite if every term is (an overflow of finite terms is told apart by the full test)
            if not math.isfinite(sum(values)) and not all(map(math.isfinite, values)):
                raise ValueError("wrench_source(t) must be finite")
        else:
            values = _vector6("wrench_source(t)", load).tolist()
        at = self._noise_at
        if at == len(self._noise) or self._noise_rng is not self.rng:  # used up, or a new generator set
            self._noise, at = self._draw_noise(), 0
        self._noise_at = at + 1
        return [
            w + b + d * t + e
            # 6 each (values checked above); zip's keyword alone would cost ~a fifth of the comprehension
            for w, b, d, e in zip(values, self._bias, self._drift, self._noise[at])  # noqa: B905
        ]

    def _draw_noise(self) -> list[list[float]]:
        """The noise of the next NOISE_BLOCK_RECORDS records, 6 a record: standard normals from ``rng`` (the
        stream of one draw of 6 per record) times noise_std, each product numpy's IEEE one, as in Python."""
        self._noise_rng = self.rng
        normals = self.rng.standard_normal((NOISE_BLOCK_RECORDS, 6))
        return (normals * self._noise_std_array).tolist()  # a list of 6 per record

    def handle_request(self, data: bytes, sender: tuple[str, int]) -> None:
        """Act on one RDT request from ``sender``: start streaming to it, stop, or bias; a malformed one is
        counted and ignored."""
        try:
            request = decode_request(data)
        except RdtDecodeError:
            self.malformed_requests += 1
            return
        if request.command in (CMD_START_REALTIME, CMD_START_BUFFERED):  # buffered served as real time
            self._client = sender
            self._remaining = request.sample_count or None
        elif request.command == CMD_STOP_STREAMING:
            self._client = None
        elif request.command == CMD_SET_SOFTWARE_BIAS:
            self._tare = list(self._last_raw)

    def _serve_requests(self) -> None:
        udp_ready, tcp_ready = self._readable()  # one readiness check instead of two failing calls
        if udp_ready:
            self._serve_udp()
        if tcp_ready:
            self._serve_calibration()

    def _serve_udp(self) -> None:
        for _ in range(MAX_REQUESTS_PER_STEP):
            try:
                data, sender = self.udp.recvfrom(64)
            except (BlockingIOError, InterruptedError, ConnectionRefusedError):
                break
            self.handle_request(data, sender)

    def _serve_calibration(self) -> None:
        try:
            conn, _ = self.tcp.accept()
        except (BlockingIOError, InterruptedError):
            return
        with conn:
            conn.settimeout(0.5)
            try:
                data = b""
                deadline = time.monotonic() + 0.5
                while len(data) < 20 and time.monotonic() < deadline:
                    chunk = conn.recv(20 - len(data))
                    if not chunk:
                        break
                    data += chunk
                if is_calibration_request(data):
                    conn.sendall(encode_calibration_response(self.calibration))
                else:
                    self.malformed_requests += 1
            except OSError:
                self.malformed_requests += 1

    def _emit_record(self, t: float) -> None:
        try:
            raw, status = self._raw_floats(t), 0
        except ValueError:  # a broken load (NaN, inf, wrong shape): flag it as the sensor flags a fault
            raw, status = self._last_raw, STATUS_SOURCE_FAULT
        self._last_raw = raw
        # The sensor samples whether or not it streams.
        self._ft_sequence = (self._ft_sequence + 1) & 0xFFFFFFFF
        target = self._client
        if target is None:
            return
        self._rdt_sequence = sequence = (self._rdt_sequence + 1) & 0xFFFFFFFF
        packer = self._packer
        if packer.calibration is not self.calibration:  # a calibration set since
            packer = self._packer = RecordPacker(self.calibration)
        packet = packer.pack(sequence, self._ft_sequence, status, raw, self._tare)  # encode_record's bytes
        if self._remaining is not None:
            self._remaining -= 1
            if self._remaining <= 0:
                self._client, self._remaining = None, None
        if sequence in self.drop_sequences:
            return
        if sequence in self.delay_sequences:
            self._held = bytes(packet)  # the packer's buffer is overwritten by the next record
            return
        self._send(packet, target)
        if self._held is not None:
            self._send(self._held, target)
            self._held = None

    def _send(self, packet: bytes | bytearray, target: tuple[str, int] | None) -> None:
        if target is None:
            return
        try:
            self.udp.sendto(packet, target)
            self.records_sent += 1
        except OSError:
            pass  # the client went away; the real sensor does not care either

    def step(self, dt: float) -> int:
        """Handle pending requests, then emit the records sampled in [t, t + dt) of sensor time."""
        if not 0.0 < dt < math.inf:  # NaN fails both
            raise ValueError(f"dt must be a positive finite number, got {dt!r}")
        lock = self._lock
        lock.acquire()  # as `with`, at half its cost (no bound __enter__/__exit__ made per call)
        try:
            if self._readable.any():
                self._serve_requests()
            self.time_ns = time_ns = self.time_ns + (dt * 1e9).__round__()  # round(), without its look-up
            emitted = 0
            while (t_ns := self._next_record_ns) < time_ns:
                self._emit_record(t_ns * 1e-9)
                self._next_record += 1
                self._next_record_ns = (self._next_record * 1e9 / self.rate_hz).__round__()
                emitted += 1
            return emitted
        finally:
            lock.release()

    def start(self) -> None:
        """Serve in a thread, in real time, until :meth:`close`."""
        self._background.start()

    def _serve(self, halt: threading.Event) -> None:
        """Real time: wake on a request or after one record period, emit what the wall clock made due."""
        period = 1.0 / self.rate_hz
        last = time.monotonic()
        while not halt.is_set():
            select.select([self.udp, self.tcp], [], [], period)
            now = time.monotonic()
            self.step(max(now - last, 1e-9))
            last = now

    def close(self) -> None:
        """Stop the thread (if any) and close both sockets."""
        self._background.stop()
        self.udp.close()
        self.tcp.close()
