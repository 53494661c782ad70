"""What every config value may be: one declaration per field, one check for all of them.

A config dataclass declares each field with `setting(default, spec)`: its kind (a number, a whole
number, true or false, one of some names, a list of numbers, a part of a bigger config) and its
bounds, and whether it may also be a (min, max) range drawn per environment or null. Its
`__post_init__` calls `check_fields(self)`, which checks every field against its spec, so a field
added without one fails at once, and a bad value is one `SettingError` naming the config and the
field ("LidarConfig.max_range must be a finite number in (0, 1000], got inf"), whether it came from
code, a world file or `--set`. The world tree turns that into its dotted key (`world.lidar.max_range`).

Numbers are finite: an infinity or NaN is never what a user meant and breaks what reads the value
later (strict JSON refuses `Infinity` in the robot's policy.json). Whole numbers are ints (1.5 and
1800.0 are refused: a count written as a float is a typo or a unit slip). True and false are bools
(the string "false" would read as true).

Plain Python, no NumPy: the robot's row-map config uses it too.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import reprlib
from dataclasses import dataclass

NUMBER, WHOLE, BOOL, CHOICE, TEXT, SEQUENCE, PART = "number", "whole", "bool", "choice", "text", "sequence", "part"
SPEC_KEY = "croprl.spec"  # where `setting` keeps a field's spec in its dataclass metadata

# a refused value is quoted, not dumped: a list of a million numbers stays one short line
_SHORT = reprlib.Repr()
_SHORT.maxstring, _SHORT.maxother, _SHORT.maxlist, _SHORT.maxtuple, _SHORT.maxdict = 60, 60, 8, 8, 4


class SettingError(ValueError):
    """A config value refused. `name` is the field, so a tree of configs can name its dotted key."""

    def __init__(self, owner: str, name: str, problem: str):
        super().__init__(f"{owner}.{name} {problem}")
        self.owner, self.name, self.problem = owner, name, problem


@dataclass(frozen=True)
class Spec:
    kind: str
    low: float | None = None
    high: float | None = None
    low_open: bool = False  # the bound itself is refused
    high_open: bool = False
    pair: bool = False  # a (min, max) range of such values is allowed too
    optional: bool = False  # None (YAML's null) is allowed too
    choices: tuple = ()  # CHOICE
    item: Spec | None = None  # SEQUENCE: each element's spec
    length: tuple[int, int] = (1, 1)  # SEQUENCE: fewest and most elements
    part: type | None = None  # PART: the config class

    def describe(self) -> str:
        if self.kind == BOOL:
            text = "true or false"
        elif self.kind == CHOICE:
            text = "one of " + ", ".join(str(c) for c in self.choices)
        elif self.kind == TEXT:
            text = "a non-empty string"
        elif self.kind == PART:
            text = f"a {self.part.__name__}"
        elif self.kind == SEQUENCE:
            text = f"a list of {self.length[0]} to {self.length[1]} values, each {self.item.describe()}"
        else:
            text = ("a whole number" if self.kind == WHOLE else "a finite number") + self._bounds()
        if self.pair:
            text += " or a (min, max) pair of them"
        return text + (", or null" if self.optional else "")

    def _bounds(self) -> str:
        if self.low is not None and self.high is not None:
            opening, closing = "(" if self.low_open else "[", ")" if self.high_open else "]"
            return f" in {opening}{_show(self.low)}, {_show(self.high)}{closing}"
        if self.low is not None:
            return f" {'>' if self.low_open else '>='} {_show(self.low)}"
        if self.high is not None:
            return f" {'<' if self.high_open else '<='} {_show(self.high)}"
        return ""

    def problem(self, value) -> str | None:
        """None if `value` is allowed, else what is wrong ("must be ..., got ...")."""
        if value is None and self.optional:
            return None
        if self.pair and isinstance(value, list | tuple) and len(value) == 2 and all(map(self._fits, value)):
            if value[0] > value[1]:
                return f"must be a (min, max) pair with min <= max, got min {value[0]!r} > max {value[1]!r}"
            return None
        if self._fits(value):
            return None
        return f"must be {self.describe()}, got {_SHORT.repr(value)}"

    def _fits(self, value) -> bool:
        if self.kind == BOOL:
            return isinstance(value, bool)
        if self.kind == CHOICE:
            return isinstance(value, str) and value in self.choices
        if self.kind == TEXT:
            return isinstance(value, str) and value != ""
        if self.kind == PART:
            return isinstance(value, self.part)
        if self.kind == SEQUENCE:
            lo, hi = self.length
            return isinstance(value, list | tuple) and lo <= len(value) <= hi and all(map(self.item._fits, value))
        if isinstance(value, bool) or not isinstance(value, numbers.Integral if self.kind == WHOLE else numbers.Real):
            return False
        if self.kind == NUMBER and not _finite(value):
            return False
        if self.low is not None and (value < self.low or (self.low_open and value == self.low)):
            return False
        return self.high is None or not (value > self.high or (self.high_open and value == self.high))


def _finite(value) -> bool:
    try:
        return math.isfinite(value)
    except OverflowError:  # an int beyond any float
        return False


def _show(bound) -> str:
    if isinstance(bound, int) and bound >= 2**20 and bound & (bound - 1) == 0:
        return f"2**{bound.bit_length() - 1}"
    return f"{bound:g}"


def _bounded(kind, at_least, above, at_most, below, **options) -> Spec:
    if (at_least is not None and above is not None) or (at_most is not None and below is not None):
        raise TypeError("give one lower and one upper bound at most")
    low, high = (above if above is not None else at_least), (below if below is not None else at_most)
    return Spec(kind, low, high, low_open=above is not None, high_open=below is not None, **options)


def number(*, at_least=None, above=None, at_most=None, below=None, pair=False, optional=False) -> Spec:
    """A finite number within the bounds given (`above`/`below` refuse the bound itself)."""
    return _bounded(NUMBER, at_least, above, at_most, below, pair=pair, optional=optional)


def whole(*, at_least=None, above=None, at_most=None, below=None, pair=False, optional=False) -> Spec:
    """An int within the bounds given."""
    return _bounded(WHOLE, at_least, above, at_most, below, pair=pair, optional=optional)


def flag() -> Spec:
    return Spec(BOOL)


def choice(*options: str, optional: bool = False) -> Spec:
    return Spec(CHOICE, choices=options, optional=optional)


def text() -> Spec:
    return Spec(TEXT)


def sequence(item: Spec, fewest: int, most: int, optional: bool = False) -> Spec:
    return Spec(SEQUENCE, item=item, length=(fewest, most), optional=optional)


def part(cls: type) -> Spec:
    return Spec(PART, part=cls)


# Seeds: the fields' seeds are int64 tensors (croprl.sim.hashing hashes their two 32-bit halves), and
# torch's generators take nothing at or beyond 2**64
SEED = whole(at_least=0, below=2**63)


def setting(default=dataclasses.MISSING, spec: Spec | None = None, *, factory=dataclasses.MISSING):
    """A dataclass field with its default (or default factory) and its spec."""
    if spec is None:
        raise TypeError("a setting needs its spec")
    return dataclasses.field(default=default, default_factory=factory, metadata={SPEC_KEY: spec})


def check_fields(config) -> None:
    """Check every field of a config dataclass against its spec; SettingError on the first bad one."""
    owner = type(config).__name__
    for f in dataclasses.fields(config):
        if SPEC_KEY not in f.metadata:
            raise TypeError(f"{owner}.{f.name} declares no spec: declare it with config_spec.setting")
        problem = f.metadata[SPEC_KEY].problem(getattr(config, f.name))
        if problem is not None:
            raise SettingError(owner, f.name, problem)


def refuse(config, name: str, problem: str):
    """A value that passed its own spec but not a check across fields: raise it naming `name`."""
    raise SettingError(type(config).__name__, name, problem)


def check_value(label: str, value, spec: Spec) -> None:
    """One value outside a config dataclass (a seed, a command-line position): ValueError naming `label`."""
    problem = spec.problem(value)
    if problem is not None:
        raise ValueError(f"{label} {problem}")
