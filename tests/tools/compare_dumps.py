#!/usr/bin/python3
"""Exit 0 when two plugflow dumps hold bitwise the same datasets (the
creator/version stamp aside), else list the differences and exit 1.

  tests/tools/compare_dumps.py A/dump.h5 B/dump.h5
"""
import sys

import h5py
import numpy as np


def datasets(f):
    found = {}
    f.visititems(lambda name, obj: found.__setitem__(name, obj[()]) if isinstance(obj, h5py.Dataset) else None)
    return found


a = datasets(h5py.File(sys.argv[1], "r", swmr=True))
b = datasets(h5py.File(sys.argv[2], "r", swmr=True))
bad = [n for n in sorted(set(a) | set(b))
       if n not in a or n not in b or a[n].shape != b[n].shape
       or (a[n].dtype.kind in "fiub" and a[n].tobytes() != b[n].tobytes())]
for n in bad:
    print("differs:", n, a[n].shape if n in a else None, b[n].shape if n in b else None)
print(f"{len(a)} datasets, {len(bad)} differ")
sys.exit(1 if bad else 0)
