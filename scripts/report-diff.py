#!/usr/bin/env python3
"""Compares two study folders' report.json files, leaving out the measured
wall-clock fields (ns_per_step, train_seconds, seconds) that no two runs
share; exits 1 naming the first field that differs.

usage: scripts/report-diff.py A/report.json B/report.json
"""
import json
import sys

MEASURED = {"ns_per_step", "train_seconds", "seconds"}


def diff(a, b, path="$"):
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            if k in MEASURED:
                continue
            if k not in a or k not in b:
                return f"{path}.{k}: only in {'the second' if k in b else 'the first'}"
            d = diff(a[k], b[k], f"{path}.{k}")
            if d:
                return d
        return None
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return f"{path}: {len(a)} against {len(b)} entries"
        for i, (x, y) in enumerate(zip(a, b)):
            d = diff(x, y, f"{path}[{i}]")
            if d:
                return d
        return None
    return None if a == b else f"{path}: {a!r} against {b!r}"


def main():
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    a, b = (json.load(open(p)) for p in sys.argv[1:])
    d = diff(a, b)
    if d:
        print(f"{sys.argv[1]} and {sys.argv[2]} differ at {d}")
        sys.exit(1)
    print(f"{sys.argv[1]} and {sys.argv[2]}: the same numbers (timings aside)")


if __name__ == "__main__":
    main()
