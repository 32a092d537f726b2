"""Process checks shared by the tests of forked workers (hil.engine.worker, hil.log.background)."""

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
