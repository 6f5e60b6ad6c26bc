"""replay.csv's fast writer against the csv module itself (the oracle): the same bytes for
numbers, NaN, infinities, -0, integers and text that needs quoting."""

from __future__ import annotations

import csv
import io

import numpy as np

from companion.app.replay import csv_body


def test_rows_are_the_csv_modules() -> None:
    rng = np.random.default_rng(3)
    rows = {
        "t_s": np.concatenate([rng.normal(0, 1e3, 50), [np.nan, np.inf, -np.inf, -0.0, 1e16]]),
        "seq": rng.integers(-1, 2**40, 55),
        "f32": rng.normal(0, 1, 55).astype(np.float32),
        "mode": np.array(["AUTO", "a,b", 'say "hi"', "two\nlines", "", "?"] * 9 + ["x"],
                         dtype=object),
    }
    ref = io.StringIO()
    csv.writer(ref).writerows(zip(*[[v if isinstance(v, str) else f"{v:.7g}"
                                     for v in np.asarray(c).tolist()] for c in rows.values()],
                                  strict=True))
    assert csv_body(rows) == ref.getvalue()
