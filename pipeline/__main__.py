"""``python -m pipeline``: the command line. The commands are plain functions in
:mod:`pipeline.app`, which tests call in-process; this only hands them ``sys.argv`` and
exits with the status they return."""

from .app import run

if __name__ == "__main__":
    raise SystemExit(run())
