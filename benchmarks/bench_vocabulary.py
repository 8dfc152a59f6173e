"""Benchmark the vocabulary tree on ``bow_bench`` against its speed goals and METHODS.md §2.

Like for like with the references: ORB-300 descriptors of 3000 images, K = 10, L = 5, vocabulary
trained on images 0-999, one core (BLAS and OpenMP threads pinned to 1 before NumPy is imported,
``workers=1``)::

    python benchmarks/bench_vocabulary.py                      # this checkout, ~1 minute
    python benchmarks/bench_vocabulary.py --baseline ../main --rounds 3   # before / after
    python benchmarks/bench_vocabulary.py --train-images 200 --images 600 --levels 4   # quick

The four goal figures, CPU time of this process (the machine may be shared: CPU time is the
fair "one core" figure), each the median of ``--repeats`` runs:

* transform one image per call: ``transform(descriptors, [0, n])`` for every image in turn,
  ms per call;
* query: one image's BoW vector (already transformed) scored against all images of the
  database, then its top 10, ms per query (:class:`topomap.kernels.inverted.InvertedIndex`;
  code without it: SciPy's product with the database's transpose built beforehand);
* load: ``VocabularyTree.load`` of the saved tree, ms (every check of the file included);
* training: ``fit`` on images 0-999, s.

``--baseline DIR`` runs this script in child processes alternately on the checkout at DIR and on
this one (``--rounds`` each, medians of their medians), prints both with their ratio, and checks
that both give the same outputs bit for bit: the SHA-256 of every descriptor's word, of the BoW
vectors (all images in one call and one image per call), of the query scores and of the saved
file.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # one core, like the reference measurements

import argparse  # noqa: E402
import hashlib  # noqa: E402
import json  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

try:
    import topomap  # noqa: F401
except ImportError:  # run from a checkout without installing
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from topomap.datasets import shared_data_dir  # noqa: E402
from topomap.vocabulary import VocabularyTree, flat_words  # noqa: E402

# the goals (bow_bench, K = 10, L = 5, one core)
GOALS = {"transform_ms": 0.10, "query_ms": 0.3, "load_ms": 1.0, "train_s": 3.0}
# METHODS.md §2, measured on this machine (one core, same data, vocabulary on images 0-999)
REFERENCE = {
    "train_s": {"DBoW3": 12.0, "FBoW": 8.4},
    "transform_ms": {"DBoW3": 0.25, "FBoW": 0.05},
    "query_ms": {"DBoW3": 1.8},
    "load_ms": {"DBoW3": 23.0, "FBoW": 1.9},
}
ROWS = [  # key, label, unit
    ("transform_ms", "transform, one image per call (ms/call)", 1e3),
    ("query_ms", "query: one BoW vector vs all images + top 10 (ms)", 1e3),
    ("load_ms", "load a saved vocabulary (ms)", 1e3),
    ("train_s", "training, images 0-999 (s)", 1.0),
    ("batch_ms", "transform, all images in one call (ms/image)", 1e3),
    ("query_transform_ms", "query incl. transforming the image (ms)", 1e3),
    ("first_ms", "new process: import, load, first transform (ms)", 1e3),
]


def cpu_median(fn: Callable[[], Any], repeats: int) -> tuple[Any, float]:
    """``fn()``'s result and the median of its CPU times (seconds) over ``repeats`` runs."""
    times, out = [], None
    for _ in range(max(1, repeats)):
        c = time.process_time()
        out = fn()
        times.append(time.process_time() - c)
    return out, float(np.median(times))


def digest(*arrays: np.ndarray) -> str:
    h = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(a)
        h.update(f"{a.dtype.str}{a.shape}".encode())
        h.update(a.tobytes())
    return h.hexdigest()[:16]


COLD = """
import sys, time
import numpy as np
c = time.process_time()
from topomap.vocabulary import VocabularyTree
voc = VocabularyTree.load(sys.argv[1])
voc.workers = 1
data = np.load(sys.argv[2])
x = data["descriptors"][: data["offsets"][1]]
voc.transform(x, [0, len(x)])
print(time.process_time() - c)
"""


def cold_start(vocabulary: Path, data: Path) -> float:
    """CPU seconds of a new process's import, load and first one-image transform."""
    import topomap as package

    env = {**os.environ, "PYTHONPATH": str(Path(package.__file__).resolve().parent.parent)}
    cmd = [sys.executable, "-c", COLD, str(vocabulary), str(data)]
    run = subprocess.run(cmd, check=True, env=env, capture_output=True, text=True)
    return float(run.stdout.split()[-1])


def scorer(db: Any) -> Callable[[Any], np.ndarray]:
    """One query's scores against every database row: the inverted index, or (code without
    it) SciPy's product with the database's transpose."""
    try:
        from topomap.kernels.inverted import InvertedIndex
    except ImportError:
        inverted = db.T.tocsr()
        return lambda q: (q @ inverted).toarray().ravel()
    index = InvertedIndex(db)
    return lambda q: index.scores(q)[0]


def top10(scores: np.ndarray) -> np.ndarray:
    """The 10 best images, best first, ties to the lower index (the same for every version)."""
    kth = -np.partition(-scores, 9)[9] if len(scores) > 10 else scores.min()
    cand = np.flatnonzero(scores >= kth)
    return cand[np.lexsort((cand, -scores[cand]))][:10]


def measure(args: argparse.Namespace, path: Path) -> dict[str, Any]:
    """Every figure of this checkout (seconds) and the digests of its outputs."""
    data = np.load(path)
    x_all, off_all = data["descriptors"], data["offsets"]
    n_img = min(args.images, len(off_all) - 1)
    x, off = x_all[: off_all[n_img]], off_all[: n_img + 1]
    n_train = min(args.train_images, n_img)
    x_train, off_train = x[: off[n_train]], off[: n_train + 1]
    images = [(x[off[i] : off[i + 1]], np.array([0, off[i + 1] - off[i]])) for i in range(n_img)]
    out: dict[str, Any] = {
        "n_images": n_img,
        "n_descriptors": len(x),
        "n_train": n_train,
        "n_train_descriptors": len(x_train),
        "numpy": np.__version__,
    }

    def new_tree() -> VocabularyTree:
        return VocabularyTree(
            args.branching,
            args.levels,
            seed=args.seed,
            max_descriptors=args.max_descriptors,
            workers=1,  # one core, like the references (the tree does not depend on it)
            quiet=True,
        )

    with tempfile.TemporaryDirectory() as tmp:
        p = Path(tmp) / "voc.bundle"
        new_tree().fit(x_train[:5000], [*off_train[off_train <= 5000].tolist(), 5000])  # warm-up
        voc, out["train_s"] = cpu_median(
            lambda: new_tree().fit(x_train, off_train), args.train_repeats
        )
        voc.save(p)
        out["file_bytes"] = p.stat().st_size
        out["n_words"] = voc.n_words_
        file_sha = hashlib.sha256(p.read_bytes()).hexdigest()[:16]

        # a new process: import, load and the first transform pay for anything done once
        out["first_ms"] = float(np.median([cold_start(p, path) for _ in range(3)]))
        _, out["load_ms"] = cpu_median(lambda: VocabularyTree.load(p), max(20, args.repeats))

    voc.workers = 1
    words = voc.words(x)
    db, batch = cpu_median(lambda: voc.transform(x, off), args.repeats)
    out["batch_ms"] = batch / n_img

    def per_call() -> list[Any]:
        return [voc.transform(d, o) for d, o in images]

    vectors, t_call = cpu_median(per_call, args.repeats)
    out["transform_ms"] = t_call / n_img

    q_ids = np.linspace(0, n_img - 1, min(args.queries, n_img)).astype(int)
    score = scorer(db)
    qvec = [vectors[i] for i in q_ids]

    def query_all() -> list[tuple[np.ndarray, np.ndarray]]:
        return [(s, top10(s)) for s in map(score, qvec)]

    def query_transform_all() -> list[np.ndarray]:
        return [top10(score(voc.transform(*images[i]))) for i in q_ids]

    answers, t_q = cpu_median(query_all, args.repeats)
    out["query_ms"] = t_q / len(q_ids)
    _, t_qt = cpu_median(query_transform_all, args.repeats)
    out["query_transform_ms"] = t_qt / len(q_ids)
    out["self_top1"] = float(np.mean([t[0] == i for (_, t), i in zip(answers, q_ids, strict=True)]))

    per_call_csr = [(v.data, v.indices, v.indptr) for v in vectors]
    out["digests"] = {
        "saved file": file_sha,
        "idf": digest(voc.idf_),
        "words (all descriptors)": digest(words),
        "BoW vectors, one call": digest(db.data, db.indices, db.indptr),
        "BoW vectors, one call per image": digest(*[a for t in per_call_csr for a in t]),
        "query scores": digest(*[s for s, _ in answers]),
        "query top 10": digest(*[t for _, t in answers]),
    }

    if args.flat_images:  # flat brute force over the same words, on a few images
        f_ids = np.linspace(0, n_img - 1, min(args.flat_images, n_img)).astype(int)
        xf = np.concatenate([images[i][0] for i in f_ids])
        centres = voc.level_centres_[-1]
        flat, fl = cpu_median(lambda: flat_words(xf, centres, voc.binary_), 1)
        tree, tr = cpu_median(lambda: voc.words(xf), args.repeats)
        out["flat"] = {
            "images": len(f_ids),
            "descriptors": len(xf),
            "flat_ms": fl * 1e3 / len(f_ids),
            "tree_ms": tr * 1e3 / len(f_ids),
            "agree": float(np.mean(flat == tree)),
        }
    return out


def child(args: argparse.Namespace, checkout: Path, out_json: Path) -> dict[str, Any]:
    """This script on ``checkout``'s topomap in a new process (its figures and digests)."""
    cmd = [sys.executable, str(Path(__file__).resolve()), "--json", str(out_json)]
    for key in ("data", "train_images", "images", "branching", "levels", "max_descriptors"):
        if getattr(args, key) is not None:
            cmd += [f"--{key.replace('_', '-')}", str(getattr(args, key))]
    for key in ("seed", "queries", "repeats", "train_repeats"):
        cmd += [f"--{key.replace('_', '-')}", str(getattr(args, key))]
    cmd += ["--flat-images", "0"]
    env = {**os.environ, "PYTHONPATH": str(checkout.resolve())}
    subprocess.run(cmd, check=True, env=env)
    result: dict[str, Any] = json.loads(out_json.read_text())
    return result


def report(runs: dict[str, list[dict[str, Any]]]) -> bool:
    """Print the figures (medians over rounds), ratios and goals; True when outputs agree."""
    names = list(runs)
    first = runs[names[-1]][0]
    print(
        f"bow_bench: {first['n_images']} images, {first['n_descriptors']:,} descriptors; "
        f"training on images 0-{first['n_train'] - 1} ({first['n_train_descriptors']:,} "
        f"descriptors); {first['n_words']:,} words; {first['file_bytes'] / 1e6:.1f} MB file"
    )
    print(
        f"numpy {first['numpy']}, load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} "
        f"cores; CPU time, medians of {len(runs[names[-1]])} round(s) of medians"
    )
    med = {n: {k: float(np.median([r[k] for r in runs[n]])) for k, _, _ in ROWS} for n in names}
    head = "| measure | " + " | ".join(names) + " |"
    if len(names) == 2:
        head += " after / before |"
    head += " goal | / goal | references |"
    print()
    print(head)
    print("|" + "---|" * head.count(" |"))
    for key, label, unit in ROWS:
        cells = [f"{med[n][key] * unit:.3f}" for n in names]
        line = f"| {label} | " + " | ".join(cells) + " |"
        if len(names) == 2:
            line += f" {med[names[1]][key] / med[names[0]][key]:.2f} |"
        goal = GOALS.get(key)
        now = med[names[-1]][key] * unit
        if goal is None:
            line += " | | |"
        else:
            line += f" ≤ {goal:g} | {now / goal:.2f} {'met' if now <= goal else 'NOT met'} |"
        refs = REFERENCE.get(key, {})
        line += " " + ", ".join(f"{s} {v:g}" for s, v in refs.items()) + " |"
        print(line)
    print()
    ok = True
    keys = list(first["digests"])
    for key in keys:
        seen = {r["digests"][key] for n in names for r in runs[n]}
        same = len(seen) == 1
        ok &= same
        print(f"  {key:34s} {'identical' if same else 'DIFFERENT'} ({', '.join(sorted(seen))})")
    tops = {n: float(np.median([r["self_top1"] for r in runs[n]])) for n in names}
    print(f"query sanity: an image's top-1 is itself for {tops[names[-1]]:.1%} of the queries")
    flat = first.get("flat")
    if flat:
        print(
            f"flat brute force over the same words on {flat['images']} images "
            f"({flat['descriptors']:,} descriptors): {flat['flat_ms']:.1f} ms/image against the "
            f"tree's {flat['tree_ms']:.3f} ({flat['flat_ms'] / flat['tree_ms']:.0f}x); the tree's "
            f"word is the exact nearest word for {flat['agree']:.1%} of descriptors"
        )
    return ok


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=None, help="bow_bench .npz (default: shared data)")
    ap.add_argument("--train-images", type=int, default=1000, help="train on images 0..N-1")
    ap.add_argument("--images", type=int, default=3000, help="images transformed / queried")
    ap.add_argument("--branching", type=int, default=10)
    ap.add_argument("--levels", type=int, default=5)
    ap.add_argument("--max-descriptors", type=int, default=200_000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--queries", type=int, default=300, help="query images (spread over the set)")
    ap.add_argument("--flat-images", type=int, default=10, help="images for the flat baseline")
    ap.add_argument("--repeats", type=int, default=5, help="median of N runs of each figure")
    ap.add_argument("--train-repeats", type=int, default=3, help="median of N trainings")
    ap.add_argument("--baseline", type=Path, default=None, help="checkout to compare against")
    ap.add_argument("--rounds", type=int, default=3, help="with --baseline: runs of each")
    ap.add_argument("--json", type=Path, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)

    path = args.data
    if path is None:
        root = shared_data_dir()
        if root is None:
            print("bow_bench not found: pass --data or set TOPOMAP_DATA", file=sys.stderr)
            return 1
        path = root / "bow_bench" / "orb300_3000.npz"
        args.data = path
    if args.json is not None:  # a child of --baseline
        args.json.write_text(json.dumps(measure(args, path)))
        return 0
    if args.baseline is None:
        ok = report({"this checkout": [measure(args, path)]})
    else:
        here = Path(__file__).resolve().parent.parent
        runs: dict[str, list[dict[str, Any]]] = {"before": [], "after": []}
        with tempfile.TemporaryDirectory() as tmp:
            for r in range(max(1, args.rounds)):
                for name, checkout in (("before", args.baseline), ("after", here)):
                    print(f"round {r + 1}: {name} ({checkout})", file=sys.stderr)
                    runs[name].append(child(args, checkout, Path(tmp) / f"{name}{r}.json"))
        ok = report(runs)
    full = (args.train_images, args.images, args.branching, args.levels) == (1000, 3000, 10, 5)
    if not full or args.max_descriptors != 200_000 or path.name != "orb300_3000.npz":
        print("(not the reference set-up: the goals and references are indicative only)")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
