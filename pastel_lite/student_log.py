"""One student's session log, read and replayed: its status, posterior and recommended tree.

`read_student(path)` replays a log through the PASTEL loop without writing anything (no lock, no
change to the file) and returns a `StudentLog`: "complete", "incomplete" or "invalid" with the
reason, the posterior mean of the weight shares and the recommended tree. `replay_log` is the
replay itself (the same checks as `LabelingSession.resume`); a `Trail` lets logs that start with
the same answers share their replayed states. `classroom.load_class` reads a whole class.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pastel_lite import seeding
from pastel_lite.envs import env_info
from pastel_lite.pastel import PastelConfig, PastelState, init_state, propose, recommend_tree, step, weights
from pastel_lite.posterior import Particles, draw_particles, posterior_weights
from pastel_lite.session_log import CHOICES, Answer, config_from_dict, library_version, read_log
from pastel_lite.session_view import left_is_a
from pastel_lite.trees import Tree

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
    prior, `config.particles` draws seeded by the run's seed, weighted by its answers (skipped
    questions teach nothing; with `config.forget < 1` older answers count less, as in the loop).
    """
    if state.particles is not None:
        return state.particles, weights(state)
    particles = draw_particles(state.config.particles, state.F.shape[1], seeding.stream_of(state.seed))
    answered = [r for r in state.history if not np.isnan(r.answer)]  # a skipped question teaches nothing
    if not answered:
        return particles, np.full(len(particles), 1.0 / len(particles))
    pairs = np.array([r.pair for r in answered])
    diffs = state.F[pairs[:, 0]] - state.F[pairs[:, 1]]
    counts = state.config.answer_counts([r.t for r in answered], state.t)  # as the loop's posterior forgets
    return particles, posterior_weights(particles, diffs, [r.answer for r in answered], counts)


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


def _peek(path: Path) -> tuple[str | None, tuple]:
    """The log's env id and its answers' `o` values before any damage (None and () if no header reads)."""
    try:
        header, records, _ = read_log(path, upto="last_good")
        return header.get("env_id"), tuple(float(r.get("o", -1)) for r in records)
    except (ValueError, OSError, TypeError, AttributeError):
        return None, ()
