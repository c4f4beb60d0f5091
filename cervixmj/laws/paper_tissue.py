"""Where the paper's own tissue ships: K1(t) and K2(t) of the quarter model's pin scenario on
the defaults (Table 1), sampled at every step, the ``schedule`` law's default file.

Only the path lives in laws/ (the law reads it); ``cervixmj tissue --out FILE``
(cervixmj/tissue.py) writes the file again from the model, and tests/test_laws.py holds the
shipped file equal to a fresh one. Why that run is the paper's tissue: cervixmj/tissue.py.
"""

from __future__ import annotations

from pathlib import Path

PAPER_TISSUE_CSV = Path(__file__).resolve().parent.parent / "data" / "paper_tissue.csv"
