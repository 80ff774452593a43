#!/usr/bin/env python3
"""Shrink a target's committed corpus to the seeds plus a small set covering every feature.

    python3 fuzz/minimize.py CONTROL_FILE CORPUS_DIR [BUDGET_BYTES]

CONTROL_FILE is the control file of a libFuzzer merge run with `-set_cover_merge=1
-use_counters=0 -merge_control_file=CONTROL_FILE` over the candidates (fuzz/run.sh with
FUZZ_MERGE=1 writes it): for every input it lists the features (with -use_counters=0:
essentially the coverage edges) that input reaches. `cargo fuzz cmin` keeps every input
that adds a hit-count bucket, which here is thousands of files and megabytes; this keeps
the seeds (`seed-*`, written by fuzz/seeds.py) and then picks, greedily, the input that
covers the most still-uncovered features per byte until every feature is covered or the
corpus would exceed BUDGET_BYTES (default 640 KiB: the three targets' corpora stay under
2 MB; the inputs left out then are the large ones that add a feature or two). The chosen inputs are written to CORPUS_DIR under the SHA-1 of their content; every other
non-seed file there is removed.
"""

import hashlib
import heapq
import os
import sys


def read_control(path):
    with open(path, encoding="utf-8", errors="surrogateescape") as f:
        lines = f.read().split("\n")
    n = int(lines[0])
    paths = lines[2 : 2 + n]
    features, sizes = {}, {}
    for line in lines[2 + n :]:
        p = line.split()
        if not p:
            continue
        if p[0] == "STARTED":
            sizes[int(p[1])] = int(p[2])
        elif p[0] == "FT":
            features[int(p[1])] = frozenset(map(int, p[2:]))
    return paths, features, sizes


def main():
    if len(sys.argv) not in (3, 4):
        sys.exit(__doc__)
    control, corpus = sys.argv[1], sys.argv[2]
    budget = int(sys.argv[3]) if len(sys.argv) == 4 else 640 * 1024
    paths, features, sizes = read_control(control)
    # An input that crashed or timed out during the merge has no FT line: it is not kept.
    todo = set(features)
    everything = set().union(*features.values()) if features else set()
    covered = set()
    chosen = []
    seeds = [i for i in todo if os.path.basename(paths[i]).startswith("seed-")]
    for i in seeds:
        covered |= features[i]
        todo.discard(i)
    seed_names = {os.path.basename(paths[i]) for i in seeds}
    total = sum(
        os.path.getsize(os.path.join(corpus, n)) for n in os.listdir(corpus) if n in seed_names
    )
    # Lazy greedy weighted set cover: gain per byte (plus a per-file overhead).
    cost = lambda i: sizes.get(i, 0) + 256
    heap = [(-len(features[i] - covered) / cost(i), i) for i in todo]
    heapq.heapify(heap)
    while heap and len(covered) < len(everything):
        neg, i = heapq.heappop(heap)
        gain = len(features[i] - covered)
        if gain == 0:
            continue
        score = -gain / cost(i)
        if heap and score > heap[0][0]:
            heapq.heappush(heap, (score, i))
            continue
        if total + sizes.get(i, 0) > budget:
            continue
        total += sizes.get(i, 0)
        chosen.append(i)
        covered |= features[i]
    keep = {}
    for i in chosen:
        with open(paths[i], "rb") as f:
            data = f.read()
        keep[hashlib.sha1(data).hexdigest()] = data
    for name in os.listdir(corpus):
        if not name.startswith("seed-") and name not in keep:
            os.remove(os.path.join(corpus, name))
    for name, data in keep.items():
        with open(os.path.join(corpus, name), "wb") as f:
            f.write(data)
    total = sum(os.path.getsize(os.path.join(corpus, n)) for n in os.listdir(corpus))
    print(
        f"minimize: {corpus}: {len(seeds)} seeds + {len(keep)} inputs cover "
        f"{len(covered)}/{len(everything)} features of {len(features)} candidates, {total} bytes"
    )


if __name__ == "__main__":
    main()
