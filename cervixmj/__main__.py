"""``python -m cervixmj``: the ``cervixmj`` command, the same entry point as the console script."""

from cervixmj.cli import console

if __name__ == "__main__":
    console()
