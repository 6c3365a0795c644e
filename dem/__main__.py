"""``python -m dem``: the ``dem`` command line (:mod:`dem.cli`)."""

from .cli import main

if __name__ == "__main__":
    main()
