#!/usr/bin/python3
"""The force kernel's time by pass, from a perf profile of a -g build.

    cmake -S . -B build-g -DCMAKE_BUILD_TYPE=Release -DCMAKE_CXX_FLAGS=-g
    cmake --build build-g --target plugflow
    perf record -o perf.data build-g/plugflow run SCENE.toml -o OUT --overwrite --threads 1
    bench/profile_by_pass.py perf.data build-g/plugflow

-g changes no instruction (GCC), so the profile is that of the Release
binary. Each sample's address is mapped with `addr2line -i` to its chain
of inlined source lines. The innermost line inside Kernel::group in
engine/force_loop.cpp decides its part (so an inlined helper defined above
group() counts where group() calls it), by the line ranges of the passes,
found from the pass comments in force_loop.cpp itself ("// Pass 2:", ...).
Samples outside force_loop.cpp count by their innermost file.
Prints each part's share of all samples of the binary.
"""
import collections
import os
import re
import subprocess
import sys


# Where each part of Kernel::group begins: a line of force_loop.cpp that
# starts with this text (the pass comments), and the part's name.
PART_STARTS = [
    ("void group(std::size_t G", "group set-up (own lanes, pointers)"),
    ("// Pass 1, every slot row", "pass 1 (geometry)"),
    ("// Pass 2:", "pass 2 (normal and tangential law)"),
    ("// Pass 3, in slot order", "pass 3 (Coulomb bound, history, sums)"),
    ("// Per grain: gravity, force and torque", "per grain: forces, budget works"),
    ("// The budget's pending half", "per grain (kick, drift, records, list bounds)"),
    ("GrainStore& g_;", "force_loop.cpp outside group()"),
]


def pass_ranges(source):
    """(first line, name) of each part of Kernel::group, in order."""
    marks = []
    for number, line in enumerate(open(source), start=1):
        text = re.sub(r"^\[\[[^\]]*\]\]\s*", "", line.strip())  # ([[gnu::always_inline]] void group(...)
        for start, name in PART_STARTS:
            if text.startswith(start):
                marks.append((number, name))
    return marks


def part_of(line, marks):
    part = "force_loop.cpp outside group()"
    for first, name in marks:
        if line >= first:
            part = name
    return part


def main():
    if len(sys.argv) != 3:
        sys.exit("usage: profile_by_pass.py PERF_DATA BINARY")
    data, binary = sys.argv[1], os.path.realpath(sys.argv[2])
    root = os.path.dirname(os.path.dirname(os.path.realpath(__file__)))
    marks = pass_ranges(os.path.join(root, "engine", "force_loop.cpp"))
    if len(marks) != len(PART_STARTS):
        sys.exit("profile_by_pass.py: the pass comments of engine/force_loop.cpp were not all found")
    group_first, group_last = marks[0][0], marks[-1][0]
    # The binary's text mapping: runtime address = load base + (vaddr - offset).
    mmaps = subprocess.run(["perf", "script", "-i", data, "--show-mmap-events"], capture_output=True, text=True).stdout
    base = None
    for line in mmaps.splitlines():
        m = re.search(r"MMAP2? .*\[(0x[0-9a-f]+)\((0x[0-9a-f]+)\) @ (0x[0-9a-f]+|0) .*r-xp (\S+)", line)
        if m and os.path.realpath(m.group(4)) == binary:
            base = int(m.group(1), 16) - int(m.group(3), 16)
            break
    if base is None:
        sys.exit("profile_by_pass.py: %s: no executable mapping of %s" % (data, binary))
    ips = subprocess.run(["perf", "script", "-i", data, "-F", "ip,dso"], capture_output=True, text=True).stdout
    counts = collections.Counter()
    total = 0
    for line in ips.splitlines():
        fields = line.split()
        if len(fields) < 2:
            continue
        total += 1
        if os.path.realpath(fields[1].strip("()")) == binary:
            counts[int(fields[0], 16) - base] += 1
    addresses = sorted(counts)
    out = subprocess.run(["addr2line", "-a", "-i", "-e", binary] + [hex(a) for a in addresses],
                         capture_output=True, text=True).stdout.splitlines()
    chains, current = {}, None
    for line in out:
        if line.startswith("0x"):
            current = int(line, 16)
            chains[current] = []
        elif current is not None:
            chains[current].append(line)
    parts = collections.Counter()
    for address, n in counts.items():
        chain = chains.get(address, [])
        lines = [int(re.search(r"force_loop\.cpp:(\d+)", entry).group(1)) for entry in chain
                 if re.search(r"force_loop\.cpp:\d+", entry)]
        # The innermost line inside group() (a helper defined above it,
        # inlined, counts where group() calls it); else the innermost.
        inside = [line for line in lines if group_first <= line < group_last]
        if lines:
            parts[part_of((inside or lines)[0], marks)] += n
        else:
            parts[os.path.basename(chain[-1].split(":")[0]) if chain else "?"] += n
    print("# %s: %d samples, %d in %s" % (data, total, sum(counts.values()), binary))
    for part, n in parts.most_common(20):
        print("%6.2f%%  %s" % (100.0 * n / total, part))


if __name__ == "__main__":
    main()
