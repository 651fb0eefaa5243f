"""A class's answers side by side: read a folder of students' session logs and compare them.

`load_class(directory)` replays every `*.jsonl` log of one env (read-only: no lock is taken and
no file is changed) and returns a `ClassResults`. Per student: the file stem as id, the number of
answers, "complete" / "incomplete" / "invalid" with the reason, the posterior mean of the weight
shares and the recommended tree (`student_log.read_student`, re-exported here). For the class:

- the candidates are the trees on the final Pareto front of any counted student's session (valid
  logs with at least one answer; every recommendation is among them), with the features the
  sessions measured (a tree's features depend only on the tree and the evaluation settings);
- `scores[s, j]` is candidate `j`'s expected normalised score under student `s`'s posterior
  (`posterior.expected_scores` over the candidates: per particle the utilities are rescaled to
  [0, 1] between the worst and the best candidate, then averaged over the posterior);
- the class's tree is the candidate of highest mean score over the counted students (ties: the
  first); `agreement[s, r]` is the score of `r`'s recommendation under `s`'s posterior, and
  `similarity[s, r]` the cosine similarity of their posterior mean shares minus the even split
  `1/d` (1: they lean the same way, -1: opposite ways).
"""

from __future__ import annotations

import collections
import html
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pastel_lite.envs import ENV_IDS, env_info
from pastel_lite.features import FEATURE_NAMES
from pastel_lite.posterior import expected_scores
from pastel_lite.student_log import (  # one student's log, re-exported for existing imports
    STATUSES,
    StudentLog,
    Trail,
    _peek,
    posterior_of as posterior_of,
    read_student,
    replay_log as replay_log,
)
from pastel_lite.trees import Tree, depth, n_leaves


@dataclass(frozen=True, eq=False)
class ClassResults:
    """Every log of a class folder for one env, and the class's numbers (see the module docstring)."""

    directory: Path
    env_id: str
    students: tuple[StudentLog, ...]
    """Every `*.jsonl` log of the folder, sorted by file name."""
    candidates: tuple[Tree, ...]
    """The trees on any counted student's final front, in student order, then front order."""
    F: np.ndarray
    """(c, d) features of the candidates, as the first session that met each tree measured them."""
    scores: np.ndarray
    """(n, c) expected normalised score of each candidate under each counted student's posterior."""

    @property
    def counted(self) -> tuple[StudentLog, ...]:
        """The n students whose logs enter the class's numbers (valid, at least one answer)."""
        return tuple(s for s in self.students if s.counted)

    @property
    def feature_names(self) -> tuple[str, ...]:
        """The env's feature names, in the order of `shares`' columns."""
        return FEATURE_NAMES[self.env_id]

    @property
    def shares(self) -> np.ndarray:
        """(n, d) posterior mean shares of the counted students."""
        return np.array([s.shares for s in self.counted]).reshape(-1, len(self.feature_names))

    @property
    def recommended(self) -> np.ndarray:
        """(n,) candidate index of each counted student's recommended tree."""
        return np.array([self.candidates.index(s.tree) for s in self.counted], dtype=int)

    @property
    def mean_scores(self) -> np.ndarray:
        """(c,) each candidate's mean expected score over the counted students."""
        return self.scores.mean(axis=0)

    @property
    def class_index(self) -> int | None:
        """Candidate index of the class's tree (highest mean score; None without counted students)."""
        return int(np.argmax(self.mean_scores)) if len(self.candidates) else None

    @property
    def class_tree(self) -> Tree | None:
        """The tree the class as a whole would pick."""
        return None if self.class_index is None else self.candidates[self.class_index]

    @property
    def agreement(self) -> np.ndarray:
        """(n, n): entry [s, r] is the expected score of r's recommended tree under s's posterior."""
        return self.scores[:, self.recommended]

    @property
    def similarity(self) -> np.ndarray:
        """(n, n) cosine similarity of the counted students' shares minus the even split `1/d`.

        0 with a student whose shares are exactly even (no lean).
        """
        lean = self.shares - 1.0 / self.shares.shape[1]
        norm = np.linalg.norm(lean, axis=1, keepdims=True)
        unit = np.divide(lean, norm, out=np.zeros_like(lean), where=norm > 0)
        return unit @ unit.T

    def order(self) -> np.ndarray:
        """(n,) an order of the counted students that puts similar ones next to each other.

        Average-linkage clustering on `1 - similarity`, leaves in optimal order (scipy).
        """
        n = len(self.counted)
        if n < 3:
            return np.arange(n)
        from scipy.cluster.hierarchy import leaves_list, linkage
        from scipy.spatial.distance import squareform

        distance = np.clip(1.0 - self.similarity, 0.0, None)
        np.fill_diagonal(distance, 0.0)
        condensed = squareform((distance + distance.T) / 2, checks=False)
        return leaves_list(linkage(condensed, method="average", optimal_ordering=True))

    def counts(self) -> dict[str, int]:
        """Number of logs per status, in `STATUSES` order."""
        tally = collections.Counter(s.status for s in self.students)
        return {status: tally[status] for status in STATUSES}

    def spread(self) -> dict[str, dict[str, float]]:
        """Per feature: mean, standard deviation, min and max of the counted students' shares."""
        S = self.shares
        if not len(S):
            return {}
        return {
            name: {
                "mean": float(S[:, j].mean()),
                "std": float(S[:, j].std()),
                "min": float(S[:, j].min()),
                "max": float(S[:, j].max()),
            }
            for j, name in enumerate(self.feature_names)
        }

    def table_html(self) -> str:
        """HTML table of every log: student, answers, status, reason, shares and recommended tree."""
        names = "".join(f"<th>{html.escape(n)}</th>" for n in self.feature_names)
        rows = []
        for s in self.students:
            shares = (
                ["<td></td>"] * len(self.feature_names)
                if s.shares is None
                else [f"<td>{v:.2f}</td>" for v in s.shares]
            )
            tree = ""
            if s.tree is not None:
                leaves = n_leaves(s.tree)
                tree = f"{leaves} lea{'f' if leaves == 1 else 'ves'}, depth {depth(s.tree)}"
                tree = f"candidate {self.candidates.index(s.tree)}: {tree}" if s.counted else tree
            answers = "" if s.n_queries is None else f"{s.answers} / {s.n_queries}"
            rows.append(
                f"<tr><td style='white-space:nowrap'>{html.escape(s.student)}</td>"
                f"<td style='white-space:nowrap'>{answers}</td><td>{s.status}</td>"
                f"<td style='text-align:left'>{html.escape(s.reason)}</td>{''.join(shares)}"
                f"<td style='white-space:nowrap'>{tree}</td></tr>"
            )
        head = (
            f"<tr><th>student</th><th>answers</th><th>status</th><th>reason</th>{names}"
            "<th>recommended tree</th></tr>"
        )
        return f"<table style='font-size:12px'>{head}{''.join(rows)}</table>"

    def __repr__(self) -> str:
        counts = ", ".join(f"{n} {status}" for status, n in self.counts().items())
        return (
            f"ClassResults({str(self.directory)!r}, {self.env_id}: {len(self.students)} logs ({counts}), "
            f"{len(self.candidates)} candidate trees, class tree {self.class_index})"
        )


def _read_group(paths: list[Path], env_id: str) -> list[StudentLog]:
    """`read_student` for each of `paths` in turn, each replay reusing the previous one's states."""
    trail = Trail()
    return [read_student(p, env_id, trail) for p in paths]


def load_class(directory: str | Path, env_id: str | None = None, n_jobs: int = 2) -> ClassResults:
    """Read every `*.jsonl` session log in `directory` for `env_id` and compare the students.

    `env_id=None` takes the env most logs are for (ties: the first in `ENV_IDS`); logs for another
    env are reported "invalid" with the reason. `n_jobs` joblib workers replay the logs, each a
    run of logs sorted by their answers (so that shared first answers are replayed once).
    """
    directory = Path(directory)
    if not directory.is_dir():
        raise ValueError(
            f"{directory} is not a folder; point load_class at the folder of collected "
            "session logs (the *.jsonl files the labelling widget writes)"
        )
    paths = sorted(p for p in directory.glob("*.jsonl") if not p.is_dir())
    if not paths:
        raise ValueError(
            f"{directory} holds no *.jsonl session logs; copy the students' logs "
            "(sessions/*.jsonl next to notebook 09 on their machines) into it"
        )
    if n_jobs < 1:
        raise ValueError(f"n_jobs must be at least 1, got {n_jobs}")
    peeks = {p: _peek(p) for p in paths}
    if env_id is None:
        envs = collections.Counter(e for e, _ in peeks.values() if e in ENV_IDS)
        env_id = max(ENV_IDS, key=lambda e: (envs[e], -ENV_IDS.index(e)))
    env_info(env_id)
    by_answers = sorted(paths, key=lambda p: (peeks[p][0] != env_id, peeks[p][1], p.name))
    chunks = np.array_split(np.array(by_answers, dtype=object), min(n_jobs, len(paths)))
    groups = [list(g) for g in chunks if len(g)]
    if len(groups) == 1:
        done = _read_group(groups[0], env_id)
    else:
        from joblib import Parallel, delayed

        done = [
            s
            for g in Parallel(n_jobs=len(groups))(delayed(_read_group)(g, env_id) for g in groups)
            for s in g
        ]
    students = sorted(done, key=lambda s: s.path.name)
    counted = [s for s in students if s.counted]
    features: dict[Tree, np.ndarray] = {}
    for s in counted:
        for tree, f in zip(s.front, s.front_F):
            features.setdefault(tree, f)
    candidates = tuple(features)
    F = np.array(list(features.values())).reshape(len(candidates), len(FEATURE_NAMES[env_id]))
    scores = np.array([expected_scores(s.particles, s.weights, F) for s in counted])
    scores = scores.reshape(len(counted), len(candidates))
    return ClassResults(directory, env_id, tuple(students), candidates, F, scores)
