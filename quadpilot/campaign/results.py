"""The results table: one row per case, written a batch at a time, so a kill loses nothing.

Layout of the output directory:

    parts/part-000001.parquet ...   one file per finished batch, each written to a
                                    temporary name and renamed, so a file is whole or absent
    results.parquet                 all rows, in case order: written when the campaign
                                    finishes, after which the parts are removed

``--format csv`` writes ``.csv`` files instead.  Reading takes the table and any
parts and keeps one row per key, so a kill between writing the table and
removing the parts costs nothing either.
"""

from __future__ import annotations

from pathlib import Path

import pyarrow as pa
import pyarrow.csv as pa_csv
import pyarrow.parquet as pq

from quadpilot.metrics import TrackingMetrics

from .spec import FACTORS, PER_INPUT_METRICS

FORMATS = ("parquet", "csv")
INPUT_COUNT = 4  # max_input has one value per input; both interfaces have four
ID_COLUMNS = ("key", "design", "gains_sha256")
ERROR_COLUMN = "error"  # why a flight gave no metrics (the supervisor ended it); null otherwise
_ARROW = {float: pa.float64(), int: pa.int64(), str: pa.string(), bool: pa.bool_()}


def metric_columns(metrics: tuple[str, ...]) -> list[str]:
    """Column names of the kept metrics: a per-input one becomes NAME_0 … NAME_3."""
    out = []
    for name in metrics:
        if name in PER_INPUT_METRICS:
            out += [f"{name}_{i}" for i in range(INPUT_COUNT)]
        else:
            out.append(name)
    return out


def metric_values(m: TrackingMetrics | None, metrics: tuple[str, ...]) -> dict:
    """The kept metrics of one flight as columns (all None without metrics)."""
    row = dict.fromkeys(metric_columns(metrics))
    for name in metrics if m is not None else ():
        value = getattr(m, name)
        if name in PER_INPUT_METRICS:
            if value is not None:
                row.update({f"{name}_{i}": v for i, v in enumerate(value)})
        else:
            row[name] = value
    return row


def table_schema(metrics: tuple[str, ...]) -> pa.Schema:
    fields = [pa.field(c, pa.string()) for c in ID_COLUMNS]
    fields += [pa.field(n, _ARROW[type(f.default)]) for n, f in FACTORS.items()]
    fields += [pa.field(c, pa.float64()) for c in metric_columns(metrics)]
    return pa.schema(fields + [pa.field(ERROR_COLUMN, pa.string())])


class ResultStore:
    """The table in ``out_dir``; see the module docstring for the files."""

    def __init__(self, out_dir: Path, fmt: str, schema: pa.Schema):
        if fmt not in FORMATS:
            raise ValueError(f"format must be one of {', '.join(FORMATS)}, got {fmt!r}")
        self.out_dir = Path(out_dir)
        self.fmt = fmt
        self.schema = schema
        self.parts_dir = self.out_dir / "parts"
        self.table_path = self.out_dir / f"results.{fmt}"
        for tmp in self.parts_dir.glob(".*.tmp"):
            tmp.unlink()  # a batch being written when the campaign was killed
        self._next_part = 1 + max((_part_number(p) for p in self._parts()), default=0)

    def other_format(self) -> str | None:
        """The other format, if this directory holds results in it."""
        for fmt in FORMATS:
            if fmt != self.fmt and (
                (self.out_dir / f"results.{fmt}").exists() or any(self.parts_dir.glob(f"*.{fmt}"))
            ):
                return fmt
        return None

    def has_results(self) -> bool:
        return self.table_path.exists() or bool(self._parts())

    def rows(self) -> list[dict]:
        """Every stored row, one per key (the first one read)."""
        seen: dict[str, dict] = {}
        files = ([self.table_path] if self.table_path.exists() else []) + self._parts()
        for path in files:
            for row in self._read(path).to_pylist():
                seen.setdefault(row["key"], row)
        return list(seen.values())

    def write_part(self, rows: list[dict]) -> Path:
        """One finished batch, atomically."""
        self.parts_dir.mkdir(parents=True, exist_ok=True)
        path = self.parts_dir / f"part-{self._next_part:06d}.{self.fmt}"
        self._next_part += 1
        self._write(path, rows)
        return path

    def consolidate(self, order: list[str]) -> Path:
        """Write the table with every row, the keys in ``order`` first, then drop the parts."""
        rows = self.rows()
        rank = {key: i for i, key in enumerate(order)}
        rows.sort(key=lambda r: rank.get(r["key"], len(rank)))
        self._write(self.table_path, rows)
        for part in self._parts():
            part.unlink()
        if self.parts_dir.exists() and not any(self.parts_dir.iterdir()):
            self.parts_dir.rmdir()
        return self.table_path

    def _parts(self) -> list[Path]:
        return sorted(self.parts_dir.glob(f"part-*.{self.fmt}"))

    def _write(self, path: Path, rows: list[dict]) -> None:
        table = pa.Table.from_pylist(rows, schema=self.schema)
        tmp = path.with_name(f".{path.name}.tmp")
        if self.fmt == "parquet":
            pq.write_table(table, tmp)
        else:
            pa_csv.write_csv(table, tmp)
        tmp.replace(path)

    def _read(self, path: Path) -> pa.Table:
        """A file conformed to the schema: missing columns null, extra ones dropped."""
        if self.fmt == "parquet":
            table = pq.read_table(path)
        else:
            types = {f.name: f.type for f in self.schema}
            table = pa_csv.read_csv(
                path,
                convert_options=pa_csv.ConvertOptions(column_types=types, strings_can_be_null=True),
            )
        columns = [
            table[f.name].cast(f.type)
            if f.name in table.column_names
            else pa.nulls(len(table), f.type)
            for f in self.schema
        ]
        return pa.Table.from_arrays(columns, schema=self.schema)


def _part_number(path: Path) -> int:
    return int(path.stem.split("-")[1])
