"""The one Python reader of a run's timeseries.csv (docs/outputs.md), and the one PNG
writer, shared by tools/plot_run.py, tools/report_plots.py and tools/compare_plot.py
(each imports it from its own folder).

Standard library only.
"""

import csv
import os
import tempfile

# time-series columns that hold text (why a frame was invalid, where the feature came
# from), never parsed as numbers
TEXT_COLUMNS = {"sensing_note", "feature_source"}


class TimeseriesError(Exception):
    """timeseries.csv could not be used; the message names the file (and line)."""


def _open(path):
    try:
        return open(path, newline="", encoding="utf-8")
    except OSError as e:
        raise TimeseriesError(f"{path}: cannot read: {e.strerror}") from None


def _header(reader, path, required, show_header):
    try:
        header = [h.strip() for h in next(reader)]
    except StopIteration:
        raise TimeseriesError(f"{path}:1: empty file (expected a header line)") from None
    except csv.Error as e:
        raise TimeseriesError(f"{path}:1: malformed CSV: {e}") from None
    missing = [c for c in required if c not in header]
    if missing:
        got = f" (got: {','.join(header[:8])}{',...' if len(header) > 8 else ''})" if show_header else ""
        raise TimeseriesError(f"{path}:1: header lacks column(s) {', '.join(missing)}{got}")
    return header


def read_timeseries(path, required, columns=None, show_header=False):
    """Reads timeseries.csv at path. The header must hold every column of `required`.
    `columns`: the columns to parse (floats); None: every column but TEXT_COLUMNS.
    Blank lines are skipped; every parsed value must be a number and every row as
    long as the header. Returns ({column: [float, ...]}, number of data rows); raises
    TimeseriesError (the header's first columns in the message when show_header)."""
    with _open(path) as f:
        reader = csv.reader(f)
        header = _header(reader, path, required, show_header)
        if columns is None:
            columns = [h for h in header if h not in TEXT_COLUMNS]
        index = [header.index(c) for c in columns]
        data = {c: [] for c in columns}
        rows = 0
        try:
            for row in reader:
                if not row or (len(row) == 1 and not row[0].strip()):
                    continue  # blank line
                if len(row) != len(header):
                    raise TimeseriesError(f"{path}:{reader.line_num}: expected {len(header)} fields, got {len(row)}")
                for c, i in zip(columns, index):
                    try:
                        data[c].append(float(row[i]))
                    except ValueError:
                        raise TimeseriesError(
                            f"{path}:{reader.line_num}: column {c}: not a number: {row[i]!r}") from None
                rows += 1
        except csv.Error as e:
            raise TimeseriesError(f"{path}:{reader.line_num}: malformed CSV: {e}") from None
    return data, rows


def numbered(data, column):
    """Several feature points or tools (docs/outputs.md#multipoint): point (or tool) 1's
    column, then those of points 2, 3, ... (the same name with the suffix _2, _3, ...) that
    `data` holds, as [(1, values), (2, values), ...]; [(1, values)] for a run of one point
    and one tool."""
    out = [(1, data[column])] if column in data else []
    n = 2
    while f"{column}_{n}" in data:
        out.append((n, data[f"{column}_{n}"]))
        n += 1
    return out


def save_png(fig, out, dpi):
    """Writes a matplotlib figure to `out` as PNG through a temporary file renamed into
    place (its folder made if needed): a reader never sees half a file."""
    out_dir = os.path.dirname(os.path.abspath(out))
    os.makedirs(out_dir, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix="." + os.path.basename(out) + ".", suffix=".tmp", dir=out_dir)
    try:
        with os.fdopen(fd, "wb") as f:
            fig.savefig(f, format="png", dpi=dpi)
        os.chmod(tmp, 0o644)
        os.replace(tmp, out)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
