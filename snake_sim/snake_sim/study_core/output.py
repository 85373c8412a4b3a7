"""Writing a study's results: ``<name>.json`` (metadata + rows), ``<name>.csv`` and ``<name>.png``."""
from __future__ import annotations

import csv
import json
import math
import pathlib

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402


def write_results(folder, name: str, rows: list[dict], meta: dict, plot=None) -> list[pathlib.Path]:
    """Write the three files; ``plot(figure, rows, meta)`` draws the PNG. Returns the paths."""
    folder = pathlib.Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    paths = [folder / f'{name}.json', folder / f'{name}.csv', folder / f'{name}.png']
    paths[0].write_text(json.dumps({'meta': meta, 'rows': rows}, indent=2, default=_jsonable) + '\n')
    columns = list(dict.fromkeys(key for row in rows for key in row))
    with paths[1].open('w', newline='') as stream:
        writer = csv.DictWriter(stream, fieldnames=columns)
        writer.writeheader()
        for row in rows:
            writer.writerow({k: _cell(row.get(k, '')) for k in columns})
    figure = plt.figure(figsize=(10, 6))
    if plot is not None:
        plot(figure, rows, meta)
    figure.tight_layout()
    figure.savefig(paths[2], dpi=100)
    plt.close(figure)
    return paths


def format_table(rows: list[dict], columns: list[str]) -> str:
    """A plain-text table of the given columns (floats to 4 significant digits)."""
    cells = [[_cell(row.get(c, ''), text=True) for c in columns] for row in rows]
    widths = [max(len(c), *(len(r[i]) for r in cells)) for i, c in enumerate(columns)]
    lines = ['  '.join(c.rjust(w) for c, w in zip(columns, widths))]
    lines += ['  '.join(v.rjust(w) for v, w in zip(r, widths)) for r in cells]
    return '\n'.join(lines)


def _cell(value, text: bool = False):
    if isinstance(value, float):
        if not math.isfinite(value):
            return str(value)
        return f'{value:.4g}' if text else repr(value)
    return str(value) if text else value


def _jsonable(value):
    if hasattr(value, 'tolist'):
        return value.tolist()
    raise TypeError(f'not JSON serialisable: {type(value).__name__}')
