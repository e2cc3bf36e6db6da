"""A bus with the drives for tests and the benchmark: grind-canbus (the userspace bus,
docs/can.md) and grind-co-drives (the four drive nodes of drives.h with an ideal plant:
actual = demand; each SYNC advances the drive clock by 0x60C2) from a build folder.

    with DrivesOnBus(build) as b:
        run(programme, b.url, out)
        b.status()        # the hub's counters and bus load (< status >)
"""

from __future__ import annotations

import json
import re
import signal
import socket
import subprocess
from pathlib import Path


class DrivesOnBus:
    def __init__(self, build: str | Path, bus: str = "cnc", quantum_us: int = 100,
                 drives: bool = True, bitrate: int | None = None):
        self.build = Path(build)
        self.hub_bin = self.build / "daemons" / "can" / "grind-canbus"
        self.drives_bin = self.build / "tests" / "c" / "grind-co-drives"
        self.bus, self.quantum_us, self.with_drives, self.bitrate = bus, quantum_us, drives, bitrate
        self.hub = self.drives = None
        self.port = 0
        self.url = ""
        self.drives_counters: dict | None = None

    def __enter__(self) -> "DrivesOnBus":
        args = [str(self.hub_bin), self.bus, "--port", "0"]
        if self.bitrate:
            args += ["--bitrate", str(self.bitrate)]
        self.hub = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                    text=True)
        first = self.hub.stdout.readline()
        m = re.search(r"socketcand:127\.0\.0\.1:(\d+)/", first)
        if not m:
            self.close()
            raise RuntimeError(f"grind-canbus printed no address: {first!r}")
        self.port = int(m.group(1))
        self.url = f"socketcand:127.0.0.1:{self.port}/{self.bus}"
        if self.with_drives:
            self.start_drives()
        return self

    def start_drives(self) -> None:
        self.drives = subprocess.Popen([str(self.drives_bin), self.url, str(self.quantum_us)],
                                       stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        line = self.drives.stdout.readline()
        if line.strip() != "ready":
            err = self.drives.stderr.read() if self.drives.poll() is not None else ""
            self.close()
            raise RuntimeError(f"grind-co-drives did not start: {line!r} {err}")
        self.wait_members(1)

    def status(self) -> dict:
        """The hub's status JSON (docs/can.md), asked over a connection of its own."""
        with socket.create_connection(("127.0.0.1", self.port), timeout=5) as s:
            if s.recv(64) != b"< hi >":
                raise RuntimeError("grind-canbus: no greeting")
            s.sendall(b"< status >")
            buf = b""
            while not buf.endswith(b" >"):
                chunk = s.recv(65536)
                if not chunk:
                    raise RuntimeError("grind-canbus closed the status connection")
                buf += chunk
        return json.loads(buf[len(b"< status "):-2])

    def bus_status(self) -> dict:
        return next(b for b in self.status()["buses"] if b["name"] == self.bus)

    def wait_members(self, n: int, timeout: float = 10.0) -> None:
        import time
        end = time.monotonic() + timeout
        while self.bus_status()["members"] < n:
            if time.monotonic() > end:
                raise RuntimeError(f"bus {self.bus}: fewer than {n} members")
            time.sleep(0.01)
        time.sleep(0.05)        # past the hub's join hold (20 ms)

    def stop_drives(self) -> dict | None:
        """Stops grind-co-drives; its counters (the JSON line it prints at exit)."""
        if self.drives is None:
            return None
        if self.drives.poll() is None:
            self.drives.send_signal(signal.SIGTERM)
        out, _ = self.drives.communicate(timeout=10)
        self.drives = None
        lines = [l for l in out.strip().splitlines() if l.startswith("{")]
        self.drives_counters = json.loads(lines[-1]) if lines else None
        return self.drives_counters

    def close(self) -> None:
        try:
            self.stop_drives()
        except Exception:
            if self.drives is not None:
                self.drives.kill()
                self.drives.wait()
        if self.hub is not None and self.hub.poll() is None:
            self.hub.send_signal(signal.SIGTERM)
            try:
                self.hub.communicate(timeout=10)
            except subprocess.TimeoutExpired:
                self.hub.kill()
                self.hub.wait()

    def __exit__(self, *exc) -> None:
        self.close()
