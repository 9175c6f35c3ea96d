"""``python -m testbed.cli``: the ``testbed`` command, as ``python -m testbed``."""

from testbed.cli import main

if __name__ == "__main__":
    raise SystemExit(main())
