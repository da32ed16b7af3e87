#!/usr/bin/python3
"""A polydisperse state from a monodisperse one, for the benches.

    bench/shrink_grains.py IN.data OUT.data [--min 0.8] [--seed 7] [--type 1]

Each grain of the type (default 1, the mobile grains of the benches'
states) gets its diameter multiplied by a factor drawn uniformly from
[min, 1), the same seed giving the same state; its density stays, so its
mass goes with the cube of the factor. No grain grows, so no new overlap
appears. The pile is then looser than at rest: run it for a few tau
(bench/make_flowing_state.sh OUT.data RELAXED.data 5) before timing it.
The data file must be atom_style sphere (`id type diameter density x y z
...`), as plugflow export-lammps writes it.
"""
import argparse
import random
import sys


def fail(message):
    print(f"shrink_grains.py: {message}", file=sys.stderr)
    sys.exit(2)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("source")
    parser.add_argument("target")
    parser.add_argument("--min", type=float, default=0.8, help="smallest factor, in (0, 1]")
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--type", type=int, default=1, help="the grain type to shrink")
    args = parser.parse_args()
    if not 0.0 < args.min <= 1.0:
        fail(f"--min {args.min}: wanted a factor in (0, 1]")
    try:
        lines = open(args.source).read().splitlines(keepends=True)
    except OSError as e:
        fail(f"{args.source}: {e.strerror}")
    rng = random.Random(args.seed)
    section, shrunk, out = None, 0, []
    for number, line in enumerate(lines, 1):
        words = line.split()
        if words and words[0][0].isalpha():
            section = words[0]
            if section == "Atoms" and "sphere" not in line:
                fail(f"{args.source}, line {number}: wanted 'Atoms # sphere'")
        elif section == "Atoms" and len(words) >= 7:
            try:
                grain_type, diameter = int(words[1]), float(words[2])
            except ValueError:
                fail(f"{args.source}, line {number}: wanted 'id type diameter density x y z'")
            if grain_type == args.type:
                words[2] = repr(diameter * (args.min + (1.0 - args.min) * rng.random()))
                line = " ".join(words) + "\n"
                shrunk += 1
        out.append(line)
    if shrunk == 0:
        fail(f"{args.source}: no grain of type {args.type} in its Atoms section")
    with open(args.target, "w") as f:
        f.writelines(out)
    print(f"{args.target}: {shrunk} grains of type {args.type} shrunk by factors in [{args.min}, 1)")


if __name__ == "__main__":
    main()
