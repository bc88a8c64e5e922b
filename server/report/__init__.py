"""The study report: the paper's tables, OTP accuracy by fifth, timing, workload, observer errors, model
versions and the condition comparison, computed by plain functions over the study record (docs/REPORT.md).

`record.load_record` reads sessions from SQLite into plain dataclasses; `tables`, `stats` and
`comparison` compute from those alone (no SQLite), so tests check them against hand-computed values;
`output` writes CSV, PNG (`plots`, matplotlib Agg) and HTML.
"""
