"""SIGTERM while a process shell is still starting: one line on stderr and exit status 0.

A shell's imports and kernel loading take a second or two; a SIGTERM then (a test tearing
down, a launcher giving up) met Python's default action: status 143 and no word. The
handler goes in first thing in the shell's module, before its heavy imports, when the module
runs as the program; the shell's main replaces it once it can stop cleanly (its summary)."""
import os
import signal
import sys


def exit_quietly_on_sigterm(program: str, module_name: str) -> None:
    """Install the start-up handler if `module_name` (the caller's __name__) runs as the
    program: `python -m` or the console script `program`, never for a mere import."""
    if module_name != "__main__" and os.path.basename(sys.argv[0]) != program:
        return

    def handler(signum, frame):
        try:
            sys.stderr.write(f"{program}: stopped before starting\n")
            sys.stderr.flush()
        finally:
            os._exit(0)          # nothing started, nothing to save

    signal.signal(signal.SIGTERM, handler)
