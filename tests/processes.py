"""Process checks shared by the tests of forked workers (hil.engine.worker, hil.log.background)."""

import signal
import subprocess
import sys
import time


def process_exited(pid: int, within_s: float) -> bool:
    """Whether process ``pid`` has exited (no such process, or a zombie nobody reaps) within ``within_s``:
    Linux, from /proc/PID/stat."""
    deadline = time.monotonic() + within_s
    while True:
        try:
            with open(f"/proc/{pid}/stat") as stat:
                if stat.read().rsplit(")", 1)[1].split()[0] == "Z":
                    return True
        except FileNotFoundError:
            return True
        if time.monotonic() >= deadline:
            return False
        time.sleep(0.05)


def sigkill_after_first_line(script: str, settle_s: float = 0.0) -> int:
    """Run ``script`` in a new Python, read the first line it prints (a child's pid, an int), wait
    ``settle_s``, SIGKILL the Python and return the pid: a parent that dies without closing anything."""
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    try:
        child = int(proc.stdout.readline())
        time.sleep(settle_s)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
        proc.stdout.close()
    return child
