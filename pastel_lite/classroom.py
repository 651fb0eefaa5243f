"""A class's answers side by side: read a folder of students' session logs and compare them.

`load_class(directory)` replays every `*.jsonl` log of one env (read-only: no lock is taken and
no file is changed) and returns a `ClassResults`. Per student: the file stem as id, the number of
answers, "complete" / "incomplete" / "invalid" with the reason, the posterior mean of the weight
shares and the recommended tree. For the class:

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
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pastel_lite.envs import ENV_IDS, env_info
from pastel_lite.features import FEATURE_NAMES
from pastel_lite.pastel import PastelConfig, PastelState, init_state, propose, recommend_tree, step, weights
from pastel_lite.posterior import Particles, draw_particles, expected_scores, posterior_weights
from pastel_lite.session import left_is_a
from pastel_lite.session_log import CHOICES, Answer, config_from_dict, library_version, read_log
from pastel_lite.trees import Tree, depth, n_leaves

STATUSES = ("complete", "incomplete", "invalid")


@dataclass(frozen=True, eq=False)
class StudentLog:
    """One student's log: its status and, unless invalid, the posterior and recommended tree."""

    student: str
    """The log's file stem."""
    path: Path
    status: str
    """"complete", "incomplete" or "invalid"."""
    reason: str
    """Why a log is incomplete or invalid ("" for a complete one)."""
    env_id: str | None = None
    """The env the log's header names (None if even the header does not read)."""
    answers: int = 0
    """Answers that replay (0 for an invalid log)."""
    n_queries: int | None = None
    """The session's budget of queries (None for an invalid log)."""
    shares: np.ndarray | None = None
    """(d,) posterior mean of the shares of weight per feature (sums to 1)."""
    tree: Tree | None = None
    """The tree the student's session recommends after their answers."""
    front: tuple[Tree, ...] = ()
    """The trees on the session's final Pareto front."""
    front_F: np.ndarray | None = field(default=None, repr=False)
    """(k, d) features of `front` as the session measured them."""
    particles: Particles | None = field(default=None, repr=False)
    weights: np.ndarray | None = field(default=None, repr=False)
    """(P,) posterior weights of `particles`."""

    @property
    def counted(self) -> bool:
        """Whether the log enters the class's numbers: valid and with at least one answer."""
        return self.status != "invalid" and self.answers > 0

    def __repr__(self) -> str:
        why = f", {self.reason!r}" if self.reason else ""
        return f"StudentLog({self.student!r}, {self.status}, {self.answers}/{self.n_queries} answers{why})"


@dataclass
class Trail:
    """The states a replay went through, so that a log starting with the same answers reuses them.

    Students who keep the widget's default seed all see the same first pair, and many give the
    same first answers; `load_class` replays their logs in order of their answers, so each log
    shares the longest possible start with the one before (`step` is pure, so this is exact).
    """

    start: tuple = ()
    """(env id, seed, config as JSON) of the replayed log."""
    answers: list[float] = field(default_factory=list)
    states: list[PastelState] = field(default_factory=list)
    """The state before any answer and after each of `answers`."""


def replay_log(
    path: str | Path, env_id: str | None = None, trail: Trail | None = None
) -> tuple[PastelState, str]:
    """Return the state after every answer in the log at `path` and the text of a cut-off last line.

    The same replay as `LabelingSession.resume` (every logged pair must be the pair the replay
    proposes), but the file is only read. Raises `ValueError` saying why a log does not replay.
    With `trail`, states of the previous replay are reused and `trail` then holds this log's.
    """
    header, records, dropped = read_log(path)
    env = header.get("env_id")
    env_info(env)
    if env_id is not None and env != env_id:
        raise ValueError(f"a session for {env}, not {env_id}; read it with load_class(..., env_id={env!r})")
    seed, config_data = header.get("seed"), header.get("config")
    if not isinstance(seed, int) or not isinstance(config_data, dict):
        raise ValueError("the header line lacks an integer seed or a config; not a log the widget wrote")
    start = (env, seed, json.dumps(config_data, sort_keys=True))
    old = trail if trail is not None and trail.start == start and trail.states else Trail()
    states = old.states[:1] or [init_state(env, config_from_dict(PastelConfig, config_data), seed=seed)]
    answers: list[float] = []
    budget = states[0].config.queries(env)
    if len(records) > budget:
        raise ValueError(f"holds {len(records)} answers, but the session asks only {budget} queries")
    for t, record in enumerate(records):
        state = states[-1]
        try:
            answer = Answer.from_record(record)
        except (KeyError, IndexError, TypeError, ValueError) as exc:
            raise ValueError(f"line {t + 2} is not a complete answer record ({exc!r})") from None
        a, b = pair = propose(state)
        on_left = left_is_a(seed, t)
        shown = (state.candidates[a], state.candidates[b])[:: 1 if on_left else -1]
        logged = (answer.t, answer.pair, answer.left_is_a, (answer.left, answer.right))
        if logged != (t + 1, pair, on_left, shown):
            raise ValueError(
                f"answer {t + 1} was about candidates {answer.pair}, but replaying proposes "
                f"{pair}: the log does not belong to this code/config (written by pastel_lite "
                f"{header.get('library_version')}, this is {library_version()})"
            )
        if answer.choice not in CHOICES:
            raise ValueError(f"answer {t + 1} has choice {answer.choice!r}, not one of {CHOICES}")
        answers.append(answer.o)
        same = len(old.states) > t + 1 and old.answers[: t + 1] == answers
        states.append(old.states[t + 1] if same else step(state, pair, answer.o))
    if trail is not None:
        trail.start, trail.answers, trail.states = start, answers, states
    return states[-1], dropped


def posterior_of(state: PastelState) -> tuple[Particles, np.ndarray]:
    """Return the particle posterior `(particles, (P,) weights)` of `state`'s answers.

    A run whose config keeps no posterior (the paper's Eq. 7 and vote) gets one with the default
    prior, `config.particles` draws seeded by the run's seed, weighted by its answers.
    """
    if state.particles is not None:
        return state.particles, weights(state)
    particles = draw_particles(state.config.particles, state.F.shape[1], np.random.default_rng(state.seed))
    if not state.history:
        return particles, np.full(len(particles), 1.0 / len(particles))
    pairs = np.array([r.pair for r in state.history])
    diffs = state.F[pairs[:, 0]] - state.F[pairs[:, 1]]
    return particles, posterior_weights(particles, diffs, [r.answer for r in state.history])


def read_student(path: str | Path, env_id: str | None = None, trail: Trail | None = None) -> StudentLog:
    """Return the `StudentLog` of one log; an unreadable or foreign log is "invalid" with the reason."""
    path = Path(path)
    try:
        state, dropped = replay_log(path, env_id, trail)
    except (ValueError, OSError, KeyError, TypeError) as exc:  # any damage is reported, never raised
        reason = (
            str(exc).replace(str(path), path.name)
            if isinstance(exc, (ValueError, OSError))
            else (f"not a readable session log ({type(exc).__name__}: {exc})")
        )
        return StudentLog(path.stem, path, "invalid", reason, _peek(path)[0])
    budget = state.config.queries(state.env_id)
    if state.t == 0:
        reason = "no answers yet: left out of the class's numbers"
    elif state.t < budget:
        reason = f"answered {state.t} of {budget} queries"
    else:
        reason = ""
    if dropped:
        reason = ((reason + "; ") if reason else "") + (
            f"the last line was cut off mid-write ({len(dropped)} characters), so that answer is missing"
        )
    particles, w = posterior_of(state)
    status = "complete" if state.t >= budget else "incomplete"
    front = tuple(state.candidates[i] for i in state.front)
    return StudentLog(
        path.stem,
        path,
        status,
        reason,
        state.env_id,
        state.t,
        budget,
        w @ particles.directions,
        recommend_tree(state)[1],
        front,
        state.F[state.front],
        particles,
        w,
    )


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


def _peek(path: Path) -> tuple[str | None, tuple]:
    """The log's env id and its answers' `o` values before any damage (None and () if no header reads)."""
    try:
        header, records, _ = read_log(path, upto="last_good")
        return header.get("env_id"), tuple(float(r.get("o", -1)) for r in records)
    except (ValueError, OSError, TypeError, AttributeError):
        return None, ()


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
