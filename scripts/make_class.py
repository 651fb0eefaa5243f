"""Make the example class in pastel_lite/data/classes/example/: 30 session logs of SIMULATED students.

Usage: .venv/bin/python scripts/make_class.py [--out DIR]   (about 30 s on this machine)

Each simulated student is a Bradley-Terry user (`users.SimulatedUser`) whose true weights come
from one of four groups of similar preferences, so "who agrees with whom" is visible in
notebook 10. They press the widget's buttons through `LabelingSession.answer`, so every log is
exactly what the labelling widget writes; only the times are simulated too (a lesson starting at
10:00, 5-25 s per answer), which makes the folder byte-identical on every run. Some students stop
early, one never answers, one log ends in a cut-off line (a kernel killed mid-write), one was
damaged by hand in an editor and one is a CartPole-v1 session handed in by mistake. The folder's
README.txt says the logs are simulated and `manifest.json` records each student's true weights,
group and what was done to the log (the session-log header itself is left as the widget writes it).
"""

from __future__ import annotations

import argparse
import calendar
import dataclasses
import json
import shutil
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pastel_lite.envs import CARTPOLE, POTHOLE
from pastel_lite.features import FEATURE_NAMES
from pastel_lite.pastel import PastelConfig
from pastel_lite.session import LabelingSession
from pastel_lite.session_log import read_log, rewrite_log
from pastel_lite.users import SimulatedUser

OUT = Path(__file__).resolve().parent.parent / "pastel_lite" / "data" / "classes" / "example"
SEED = 0
"""Seed of the class plan (true weights, consistency, answers, times)."""
SESSION_SEED = 0
"""Every student's session seed: notebook 09's default, as a real class would leave it."""
N_QUERIES = 12
CONFIG = dataclasses.replace(PastelConfig.quick(), n_queries=N_QUERIES)
"""The quick preset with 12 queries, so notebook 10 replays the class in seconds."""
GROUPS = {  # name: (centre of the true weights over return, simplicity, steadiness, slow_lane_share; size)
    "return first": ((0.60, 0.15, 0.15, 0.10), 9),
    "keep it simple": ((0.15, 0.60, 0.15, 0.10), 8),
    "calm driver": ((0.10, 0.10, 0.40, 0.40), 8),
    "balanced": ((0.25, 0.25, 0.25, 0.25), 3),
}
CONCENTRATION = 40.0
"""Dirichlet concentration around a group's centre: larger = more alike within a group."""
SAME_GAP = 0.01
"""A simulated student answers "about the same" when the two utilities differ by less than this."""
STOPPED = {3: 7, 11: 4, 19: 9, 24: 2, 27: 0}
"""Students (by number) who stopped early, and after how many answers (27 never answered)."""
CUT_OFF = 14
"""The student whose log ends in a cut-off line: all 12 answered, the last one only half written."""
EDITED = 29
"""The student whose log was edited by hand: line 5 lost its end."""
OTHER_ENV = 30
"""The student who handed in a CartPole-v1 session."""
LESSON_START = calendar.timegm((2026, 12, 14, 10, 0, 0))
"""Unix time of the simulated lesson's start, 10:00 UTC."""


@dataclass(frozen=True)
class Student:
    """One simulated student: true weights `theta` (d,) on the simplex, consistency `beta`."""

    number: int
    group: str
    env_id: str
    theta: tuple[float, ...]
    beta: float
    answers: int
    """Answers given before stopping (N_QUERIES = all)."""
    damage: str
    """What happened to the log afterwards: "", "cut-off last line" or "edited by hand"."""

    @property
    def name(self) -> str:
        """The log's file stem, which notebook 10 shows as the student id."""
        return f"simulated-student-{self.number:02d}"


def plan(seed: int = SEED) -> list[Student]:
    """Return the class's 30 students, in file order (deterministic in `seed`)."""
    rng = np.random.default_rng(seed)
    groups = [g for g, (_, size) in GROUPS.items() for _ in range(size)]
    groups = [groups[i] for i in rng.permutation(len(groups))] + ["return first", "return first"]
    students = []
    for number, group in enumerate(groups, start=1):
        theta = rng.dirichlet(CONCENTRATION * np.array(GROUPS[group][0]))
        beta = float(rng.uniform(10.0, 30.0))
        damage = {CUT_OFF: "cut-off last line", EDITED: "edited by hand"}.get(number, "")
        students.append(
            Student(
                number,
                group,
                CARTPOLE if number == OTHER_ENV else POTHOLE,
                tuple(float(t) for t in theta),
                beta,
                STOPPED.get(number, N_QUERIES),
                damage,
            )
        )
    return students


def answer_session(student: Student, path: Path, rng: np.random.Generator) -> None:
    """Write `student`'s session log at `path` by answering in a `LabelingSession`, as the widget does."""
    session = LabelingSession(student.env_id, path, seed=SESSION_SEED, config=CONFIG)
    user = SimulatedUser(np.array(student.theta), student.beta, rng)
    while session.t < student.answers:
        f_left, f_right = session.pair_features
        prefers_left = user.answer(f_left, f_right)  # one random draw per answer, "same" or not
        gap = float(user.utility(f_left) - user.utility(f_right))
        session.answer("same" if abs(gap) < SAME_GAP else "left" if prefers_left else "right")


def simulate_times(path: Path, start: float, rng: np.random.Generator) -> None:
    """Replace the log's wall-clock times by a lesson's: created at `start`, then 5-25 s per answer."""
    header, records, _ = read_log(path)
    header = {**header, "created": time.strftime("%Y-%m-%dT%H:%M:%S+0000", time.gmtime(start))}
    clock = start + 60.0 * rng.uniform(1.0, 5.0)  # students open the notebook at different moments
    for record in records:
        clock += rng.uniform(5.0, 25.0)
        record["time"] = round(clock, 3)
    rewrite_log(path, [header, *records])


def damage(path: Path, kind: str) -> None:
    """Damage a log as a killed kernel ("cut-off last line") or a careless editor ("edited by hand") would."""
    lines = path.read_text(encoding="utf-8").splitlines(keepends=True)
    if kind == "cut-off last line":
        lines[-1] = lines[-1][: len(lines[-1]) // 2]  # no newline: the write stopped halfway
    elif kind == "edited by hand":
        lines[4] = lines[4][:120] + "\n"  # line 5 lost its end
    else:
        raise ValueError(f'damage must be "cut-off last line" or "edited by hand", got {kind!r}')
    path.write_text("".join(lines), encoding="utf-8")


README = """\
SIMULATED CLASS - these are not answers of real people.

{n} session logs made by scripts/make_class.py: each "student" is a simulated Bradley-Terry user
(pastel_lite.users.SimulatedUser) whose true weights come from one of {groups} groups:
{names}.
They answered through LabelingSession exactly as the labelling widget of notebook 09 does
({queries} queries, PotholeWorld-v0, the quick preset); the times in the logs are simulated.
On purpose, some logs are incomplete (students who stopped early, one who never answered, one cut
off mid-write), one was damaged by hand and one is for CartPole-v1. manifest.json lists each
student's true weights and what happened to the log. Notebook 10 reads this folder.

Regenerate with: .venv/bin/python scripts/make_class.py
"""


def write_log(student: Student, directory: Path, seed: int = SEED) -> Path:
    """Write `student`'s log into `directory` (answers, simulated times, damage); return its path.

    The log is written in a scratch folder first (a session leaves a lock file beside its log) and
    only the log is copied over. Its random streams depend on `(seed, student.number)` only.
    """
    answers, times = np.random.SeedSequence([seed, student.number]).spawn(2)
    scratch = Path(tempfile.mkdtemp(prefix="make_class-"))
    try:
        path = scratch / f"{student.name}.jsonl"
        answer_session(student, path, np.random.default_rng(answers))
        simulate_times(path, LESSON_START, np.random.default_rng(times))
        if student.damage:
            damage(path, student.damage)
        return Path(shutil.copyfile(path, directory / path.name))
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


def write_class(out: Path = OUT, seed: int = SEED) -> dict:
    """Write the class's logs, README.txt and manifest.json into `out`; return the manifest."""
    out.mkdir(parents=True, exist_ok=True)
    for old in out.glob("*.jsonl"):
        old.unlink()
    students = plan(seed)
    entries = []
    for student in students:
        path = write_log(student, out, seed)
        entries.append(
            {
                "file": path.name,
                **dataclasses.asdict(student),
                "features": list(FEATURE_NAMES[student.env_id]),
            }
        )
    manifest = {
        "simulated": True,
        "made_by": "scripts/make_class.py",
        "seed": seed,
        "n_queries": N_QUERIES,
        "students": entries,
    }
    (out / "manifest.json").write_text(json.dumps(manifest, indent=1) + "\n", encoding="utf-8")
    names = ", ".join(f'"{g}"' for g in GROUPS)
    (out / "README.txt").write_text(
        README.format(n=len(students), groups=len(GROUPS), names=names, queries=N_QUERIES), encoding="utf-8"
    )
    return manifest


def main() -> None:
    """Write the example class and say how long it took."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=OUT, help=f"folder to write (default {OUT})")
    args = parser.parse_args()
    start = time.perf_counter()
    manifest = write_class(args.out)
    print(
        f"{len(manifest['students'])} simulated session logs in {args.out} "
        f"({time.perf_counter() - start:.1f} s)"
    )


if __name__ == "__main__":
    main()
