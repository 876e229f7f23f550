"""``python -m reachgrasp``: the ``reachgrasp`` command line."""

from reachgrasp.cli import main

if __name__ == "__main__":
    main()
