"""What a line of a labelling-session log holds: the header fields and one `Answer` per line.

The header carries the schema, env, seed, config, library version and creation time; each answer
line carries both trees as JSON in display order, which of them is `a`, the choice and the time.
"""

from __future__ import annotations

import dataclasses
import json
import numbers
import time
import typing
from dataclasses import dataclass
from importlib import metadata

from pastel_lite.tree_formats import from_json, to_json
from pastel_lite.trees import Tree

SCHEMA = "pastel-lite/labeling-session"
SCHEMA_VERSION = 1
CHOICES = ("left", "right", "same")
"""What a person can answer: the left tree is better, the right one is, or about the same."""
UPTO = (None, "last_good")
"""How far `scan_log`/`LabelingSession.resume` read a damaged log: None refuses it (only a
cut-off last line is set apart); "last_good" keeps the answers before the first damaged line."""
MAX_SEED = 2**63 - 1


def library_version() -> str:
    """Return the installed pastel-lite version ("unknown" when run from a bare checkout)."""
    try:
        return metadata.version("pastel-lite")
    except metadata.PackageNotFoundError:
        return "unknown"


def check_seed(seed: typing.Any) -> int:
    """Return `seed` as an int, or raise `ValueError` unless it is an integer in [0, 2**63)."""
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or not 0 <= seed <= MAX_SEED:
        raise ValueError(
            f"seed must be an integer from 0 to 2**63 - 1, got {seed!r}; "
            "pass a non-negative whole number such as seed=0"
        )
    return int(seed)


def new_header(env_id: str, seed: int, config: typing.Any) -> dict:
    """Return the header line of a new log for `env_id`, `seed` and a config dataclass."""
    record = dataclasses.asdict(config)
    evolve = getattr(config, "evolve", None)  # its fields added later are written only when used
    if evolve is not None and hasattr(evolve, "settings"):  # (`EvolveConfig.settings`): logs read as before
        record["evolve"] = evolve.settings()
    if record.get("forget") == 1.0:
        del record["forget"]
    return {
        "schema": SCHEMA,
        "version": SCHEMA_VERSION,
        "env_id": env_id,
        "seed": check_seed(seed),
        "config": record,
        "library_version": library_version(),
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }


@dataclass(frozen=True)
class Answer:
    """One logged answer: the pair `(i, k)` = (a, b) as candidate indices, shown `left`/`right`."""

    t: int
    """1-based number of this answer."""
    pair: tuple[int, int]
    left: Tree
    right: Tree
    left_is_a: bool
    choice: str
    """"left", "right" or "same"."""
    time: float
    """Unix time of the answer."""

    @property
    def o(self) -> float:
        """The answer relative to (a, b): 1 = a preferred, 0 = b preferred, 0.5 = about the same."""
        return answer_o(self.choice, self.left_is_a)

    def to_record(self, env_id: str) -> dict:
        """Return the JSON-ready log line of this answer."""
        return {
            "type": "answer",
            "t": self.t,
            "pair": list(self.pair),
            "left": json.loads(to_json(self.left, env_id=env_id)),
            "right": json.loads(to_json(self.right, env_id=env_id)),
            "left_is": "a" if self.left_is_a else "b",
            "choice": self.choice,
            "o": self.o,
            "time": self.time,
        }

    @classmethod
    def from_record(cls, record: dict) -> Answer:
        """Parse a log line written by `to_record` (`scan_log` has checked its fields)."""
        return cls(
            int(record["t"]),
            (int(record["pair"][0]), int(record["pair"][1])),
            from_json(json.dumps(record["left"])),
            from_json(json.dumps(record["right"])),
            record["left_is"] == "a",
            str(record["choice"]),
            float(record["time"]),
        )


def answer_o(choice: str, left_is_a: bool) -> float:
    """`o` of `choice` about a pair shown with `a` on the left (`left_is_a`) or on the right."""
    return 0.5 if choice == "same" else float((choice == "left") == left_is_a)
