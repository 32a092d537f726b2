"""NetFtDriver: an ATI Net F/T over RDT (UDP 49152), with the calibration read over TCP 49151.

The driver asks the sensor to stream (command 0x0002, sample count 0 = until stopped), takes the records
that arrived, converts counts to N and N m with the calibration's counts per unit, and keeps the newest
record by rdt_sequence: a gap in the sequence counts as lost records, a record older than the newest one
(reordered or duplicated) is counted and dropped, a datagram that is not a record is counted and dropped.
Its UDP socket is connected to the sensor, so only the sensor's datagrams reach it (the kernel drops any
other sender's).
"""

from __future__ import annotations

import operator
import select
import socket
import time
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from rig.ft_sensor.interface import FtSample, StreamStats
from rig.ft_sensor.rdt import (
    CALIBRATION_PORT,
    CALIBRATION_RESPONSE,
    CMD_SET_SOFTWARE_BIAS,
    CMD_START_REALTIME,
    CMD_STOP_STREAMING,
    RDT_PORT,
    RECORD,
    Calibration,
    RdtDecodeError,
    decode_calibration_response,
    encode_calibration_request,
    encode_request,
    record_fields,
    sequence_delta,
)

MAX_DATAGRAMS_PER_READ = 4096
_FLOAT64 = np.dtype(np.float64)
MISSING_WINDOW = 1024  # lost sequence numbers remembered, so that a late arrival is not counted lost


def read_calibration(host: str, port: int = CALIBRATION_PORT, timeout_s: float = 1.0) -> Calibration:
    """The sensor's calibration (units, counts per unit) by its READCALINFO exchange over TCP."""
    with socket.create_connection((host, port), timeout=timeout_s) as conn:
        conn.settimeout(timeout_s)
        conn.sendall(encode_calibration_request())
        data = b""
        deadline = time.monotonic() + timeout_s
        while len(data) < CALIBRATION_RESPONSE.size and time.monotonic() < deadline:
            chunk = conn.recv(CALIBRATION_RESPONSE.size - len(data))
            if not chunk:
                break
            data += chunk
    return decode_calibration_response(data)


class NetFtDriver:
    """The Net F/T over RDT: implements :class:`rig.ft_sensor.interface.ForceTorqueSensor`.

    ``calibration`` None reads it from the sensor (TCP ``calibration_port``); pass one to skip that (a
    sensor configured by its web page, or counts per unit from the calibration sheet).
    """

    def __init__(
        self,
        host: str,
        port: int = RDT_PORT,
        calibration: Calibration | None = None,
        calibration_port: int = CALIBRATION_PORT,
        timeout_s: float = 0.1,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if not timeout_s > 0.0:
            raise ValueError(f"timeout_s must be positive, got {timeout_s!r}")
        self.address = (host, port)
        self.timeout_s = timeout_s
        self.clock = clock
        self.calibration = calibration or read_calibration(
            host, calibration_port, timeout_s=max(timeout_s, 1.0)
        )
        self._scale = self.calibration.si_per_count_floats
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        # Room for a burst (a slow control cycle at 7 kHz streaming); the kernel caps it at rmem_max.
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        # Connected to the sensor: the kernel picks the interface (and an ephemeral port) for its route and
        # drops datagrams from any other sender, so no stray packet to this port is taken for force data.
        self.sock.connect(self.address)
        self.sock.setblocking(False)
        self._buffer = bytearray(RECORD.size + 64)  # a longer datagram is cut there (and is no record)
        self._poller = select.poll() if hasattr(select, "poll") else None
        if self._poller is not None:
            self._poller.register(self.sock, select.POLLIN)
        self._latest: FtSample | None = None
        self._missing: dict[int, None] = {}  # insertion-ordered set of lost sequence numbers
        self.received = 0
        self.lost = 0
        self.out_of_order = 0
        self.malformed = 0

    def _send(self, command: int, sample_count: int = 0) -> None:
        request = encode_request(command, sample_count)
        try:
            self.sock.send(request)
        except ConnectionRefusedError:
            # A connected UDP socket reports an ICMP "port unreachable" of an earlier request on the next
            # call, once: that error is not this request's, which is sent again.
            self.sock.send(request)

    def start(self) -> None:
        """Start real-time streaming (until stopped)."""
        self._send(CMD_START_REALTIME, 0)

    def stop(self) -> None:
        """Ask the sensor to stop streaming."""
        self._send(CMD_STOP_STREAMING)

    def bias(self) -> None:
        """Software bias: the sensor subtracts its current reading from the following ones."""
        self._send(CMD_SET_SOFTWARE_BIAS)

    def handle_datagram(self, data: bytes | bytearray, size: int | None = None) -> None:
        """Take one datagram (the first ``size`` bytes of a receive buffer ``data``, default all of it);
        anything that is not a well-formed record is counted and dropped."""
        try:
            fields = record_fields(data, size)  # decode_record's fields, without the RdtRecord
        except RdtDecodeError:
            self.malformed += 1
            return
        sequence = fields[0]
        latest = self._latest
        if (
            latest is not None
            and sequence != (latest.rdt_sequence + 1) & 0xFFFFFFFF  # not the next record
            and not self._out_of_sequence(sequence, latest.rdt_sequence)
        ):
            return
        self.received += 1
        # the six products in Python (IEEE, as numpy's), read into a new array without a list between
        wrench = np.fromiter(map(operator.mul, fields[3:], self._scale), _FLOAT64, 6)
        self._latest = FtSample(wrench, sequence, fields[1], fields[2], self.clock())

    def _out_of_sequence(self, sequence: int, newest: int) -> bool:
        """Book a record that is not the one after ``newest``: a late or repeated one (False: drop it) or
        one after lost ones (True: take it)."""
        delta = sequence_delta(sequence, newest)
        if delta <= 0:
            self.out_of_order += 1
            if sequence in self._missing:  # counted lost; it came late instead
                del self._missing[sequence]
                self.lost -= 1
            return False
        for missing in range(1, min(delta, MISSING_WINDOW + 1)):
            self._missing[(newest + missing) & 0xFFFFFFFF] = None
        while len(self._missing) > MISSING_WINDOW:
            self._missing.pop(next(iter(self._missing)))
        self.lost += delta - 1
        return True

    def poll(self, max_datagrams: int = MAX_DATAGRAMS_PER_READ) -> int:
        """Take every datagram waiting (at most ``max_datagrams``, no blocking); returns how many."""
        taken = 0
        sock, buffer, poller = self.sock, self._buffer, self._poller
        for _ in range(max_datagrams):  # bounded in reads, ICMP errors included
            # The first read asks the socket itself (a non-blocking recv_into answers "nothing waiting" as
            # poll(2) would); after a datagram, poll(2) asks whether another waits: it costs a third of a
            # failing recv (the raised BlockingIOError).
            if taken and poller is not None and not poller.poll(0):
                break
            try:
                size = sock.recv_into(buffer)
            except (BlockingIOError, InterruptedError):
                break
            except ConnectionRefusedError:  # an ICMP error from an earlier send; not a record
                continue
            taken += 1
            self.handle_datagram(buffer, size)
        return taken

    def wait_for_new(self, timeout_s: float | None = None) -> FtSample:
        """Block up to ``timeout_s`` (default the driver's) for a record newer than the last one read."""
        before = None if self._latest is None else self._latest.rdt_sequence
        deadline = time.monotonic() + (self.timeout_s if timeout_s is None else timeout_s)
        for _ in range(MAX_DATAGRAMS_PER_READ):  # bounded in count as well as in time
            self.poll()
            if self._latest is not None and self._latest.rdt_sequence != before:
                return self._latest
            remaining = deadline - time.monotonic()
            if remaining <= 0.0:
                break
            self.sock.settimeout(remaining)
            try:
                data = self.sock.recv(RECORD.size + 64)
            except (TimeoutError, BlockingIOError, InterruptedError, ConnectionRefusedError):
                data = b""
            finally:
                self.sock.setblocking(False)
            if data:
                self.handle_datagram(data)
        if self._latest is not None and self._latest.rdt_sequence != before:
            return self._latest
        raise TimeoutError(f"no new F/T record from {self.address[0]}:{self.address[1]} in time")

    @property
    def latest(self) -> FtSample | None:
        """The newest record taken so far (by :meth:`poll`), without reading the socket; None before any."""
        return self._latest

    def read_sample(self) -> FtSample:
        """The newest record after taking what arrived; waits up to ``timeout_s`` if none ever arrived."""
        self.poll()
        if self._latest is None:
            return self.wait_for_new()
        return self._latest

    def read(self) -> NDArray[np.float64]:
        """The newest wrench (a copy), [f; tau] N and N m in the sensor frame."""
        return self.read_sample().wrench.copy()

    def stats(self) -> StreamStats:
        """The stream's counters: received, lost, out of order, malformed."""
        return StreamStats(self.received, self.lost, self.out_of_order, self.malformed)

    def close(self) -> None:
        """Stop streaming and close the socket."""
        try:
            self.stop()
        except OSError:
            pass
        self.sock.close()
