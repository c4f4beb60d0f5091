"""Measure a git revision and this working tree in turns, so that both see the same machine.

Shared by the benchmarks' ``--against REV``: the revision is checked out in a temporary
worktree; each round runs the benchmark script once per tree (with that tree's cervixmj
first on the path) and collects the JSON its last line prints.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
THIS_TREE = "this tree"


def in_turns(rev: str, script: str, arguments: Callable[[bool], list[str]], rounds: int
             ) -> dict[str, list[dict]]:
    """``{rev: [...], "this tree": [...]}``: ``rounds`` JSON results of ``script`` for each,
    taken alternately; ``arguments(ours)`` gives the script's arguments for this tree (True)
    or the revision (False), which may not know the newer options."""
    with tempfile.TemporaryDirectory() as tmp:
        tree = Path(tmp) / "rev"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(tree), rev],
                       check=True, capture_output=True)
        try:
            trees = {rev: tree, THIS_TREE: ROOT}
            got: dict[str, list[dict]] = {k: [] for k in trees}
            for _ in range(rounds):
                for label, path in trees.items():
                    env = dict(os.environ, PYTHONPATH=str(path))
                    proc = subprocess.run([sys.executable, script, *arguments(path == ROOT)],
                                          env=env, cwd=path, check=True, capture_output=True,
                                          text=True)
                    got[label].append(json.loads(proc.stdout.strip().splitlines()[-1]))
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(tree)],
                           check=True, capture_output=True)
    return got
