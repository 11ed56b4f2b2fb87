"""Run configuration: every protocol value of the paper (spec 1.3), each documented, each overridable.

The CLI is generated from this dataclass, so the help text of a flag is the ``help`` of its field.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

from coopac.errors import UserError
from coopac.methods import ALGOS

VALUE_NETS = ("skip", "train")
# What a field added after a run was recorded had computed then, where that is not the field's default now:
# before --value-net existed, Implementation II always trained V.
RECORDED_BEFORE_FIELD = {"value_net": "train"}


SEED_BATCHING = ("auto", "loop", "threads", "vmap")  # how a run's seeds are stepped (coopac.seeds)
MAX_SEEDS = 1000  # in one run or sweep: a range is checked before it is expanded (0-100000000 is 6 GB in 30 s)


def _f(default, help: str, **kw):
    if isinstance(default, (list, dict, tuple)):
        return field(default_factory=lambda: type(default)(default), metadata={"help": help, **kw})
    return field(default=default, metadata={"help": help, **kw})


@dataclass(frozen=True)
class Config:
    algo: str = _f("td3", f"base method: {', '.join(ALGOS)}, or one a plugin registers (--import)")
    preset: str = _f(
        "paper",
        "values for the flags not given: paper (the seed's protocol), native (each "
        "baseline's own authors' settings) or quick (a small budget, warm-up and evaluation "
        "scaled to --steps)",
    )
    env: str = _f("HalfCheetah-v5", "Gymnasium environment id with a bounded Box action space")
    coop: str = _f(
        "none",
        "collaborative loss: none (the base method), I (Eq. 7), II (Eqs. 8-10), "
        "actor or critic (the Table 2 ablations), or a plugin's (coopac.coop.register)",
    )
    coop_reduction: str = _f(
        "sum",
        "how the collaborative loss reduces the squared action gap over action "
        "dims: sum (squared L2 norm, spec A6) or mean",
    )
    pairs: int | None = _f(
        None,
        "number of actor-critic pairs n; default: the method's own layout with "
        "--coop none, the framework's n (spec 4.1) otherwise",
    )
    seeds: list = _f([0], "seeds trained together in one process (--seed-batching says how), e.g. 0,1,2 or 0-4")
    steps: int = _f(1_000_000, "environment steps per seed, warm-up included")
    warmup: int = _f(10_000, "uniform-random steps before learning starts (no updates)")
    batch_size: int = _f(256, "minibatch size")
    buffer_size: int = _f(1_000_000, "replay capacity per seed (transitions)")
    hidden: list = _f([256, 256], "hidden widths of actors and critics")
    value_net: str = _f(
        "skip",
        "Implementation II's value net V (Eq. 10): skip (not built; V cancels from "
        "both advantages of Eq. 8, so actors and critics are the same as with train) or train "
        "(trained every iteration as the paper does, logged as value_loss, never read)",
    )
    value_hidden: list = _f([256, 256, 256, 256], "hidden widths of Implementation II's value network")
    lr_actor: float = _f(1e-3, "Adam learning rate of the actors")
    lr_critic: float = _f(1e-3, "Adam learning rate of the critics")
    lr_value: float = _f(1e-3, "Adam learning rate of value networks (Implementation II's V, N-Step's V_N)")
    gamma: float = _f(0.99, "discount factor")
    tau: float = _f(0.005, "soft target-update rate")
    target_period: int = _f(2, "target networks are updated every this many training iterations")
    actor_delay: int | None = _f(
        None, "actors are updated every this many iterations; default: the method's native value (spec A18)"
    )
    target_noise: float = _f(0.2, "std of target-policy smoothing noise, in units of the action bound")
    noise_clip: float = _f(0.5, "clip of the target-policy smoothing noise, in units of the action bound")
    explore_noise: float = _f(0.1, "std of Gaussian exploration noise, in units of the action bound")
    noise_before_select: bool = _f(
        False,
        "add exploration noise to every actor before selection (Algorithm 1 literally) instead of after (spec A19)",
    )
    eval_every: int = _f(10_000, "evaluate every this many environment steps")
    eval_episodes: int = _f(10, "episodes per evaluation (no noise, separate env seeded seed+100)")
    checkpoint_every: int | None = _f(
        None, "checkpoint every this many steps; default: every evaluation; 0 disables checkpoints"
    )
    seed_batching: str = _f(
        "auto",
        "how the seeds of a run are stepped: vmap (one batched call; best on "
        "a GPU), loop (one call per seed; bit-identical to running each seed alone), "
        "threads (loop's calls from one thread per core at once: the same numbers, "
        "faster with several seeds on a multi-core CPU) or auto (threads on a multi-core "
        "CPU, else loop; vmap on an accelerator)",
    )
    method_args: dict = _f({}, "method constants, NAME=VALUE, repeatable (e.g. lambda=0.2 for darc)")
    imports: list = _f(
        [],
        "Python modules imported first (your own methods and environments, coopac.plugins); "
        "recorded, so eval, export, --resume and load_policy import them again",
    )
    out: str = _f("runs", "root of the run directories")

    # ---------------------------------------------------------------------------------------------
    def validate(self) -> Config:
        """Raise :class:`UserError` naming the first bad value: its flag (or config key) and the value. Runs
        before anything is created on disk, for flags, ``--config`` files and recorded configs alike. Pure:
        the plugins named by ``imports`` are loaded before it (``coopac.plugins.settle``)."""
        self._check_types()
        self._check_names()
        self._check_numbers()
        return self

    def _check_names(self) -> None:
        """The registered names: method, preset, variant, value-net mode, reduction, seed batching."""
        from coopac import coop, methods

        if self.algo not in methods.available():
            raise UserError(f"unknown --algo {self.algo!r}; choose one of {', '.join(methods.available())}")
        from coopac.presets import PRESETS

        if self.preset not in PRESETS:
            raise UserError(f"unknown --preset {self.preset!r}; choose one of {', '.join(PRESETS)}")
        if self.coop not in coop.names():
            raise UserError(f"unknown --coop {self.coop!r}; choose one of {', '.join(coop.names())}")
        if self.value_net not in VALUE_NETS:
            raise UserError(f"unknown --value-net {self.value_net!r}; choose one of {', '.join(VALUE_NETS)}")
        if self.coop_reduction not in coop.REDUCTIONS:
            raise UserError(
                f"unknown --coop-reduction {self.coop_reduction!r}; choose one of {', '.join(coop.REDUCTIONS)}"
            )
        if self.seed_batching not in SEED_BATCHING:
            raise UserError(f"unknown --seed-batching {self.seed_batching!r}; choose {one_of(SEED_BATCHING)}")
        if not self.env.strip():
            raise UserError("--env is empty")

    def _check_numbers(self) -> None:
        """Budgets, rates, noises, layouts and seeds in their ranges."""
        for name in ("steps", "batch_size", "buffer_size", "target_period", "eval_every", "eval_episodes"):
            _positive_int(name, getattr(self, name))
        if self.warmup < 0:
            raise UserError(f"--warmup must be >= 0, got {self.warmup}")
        if self.warmup >= self.steps:
            hint = (
                "; for a small budget, --preset quick scales the warm-up and evaluations to --steps"
                if (self.preset != "quick")
                else ""
            )
            raise UserError(f"--warmup ({self.warmup}) must be shorter than --steps ({self.steps}){hint}")
        for name in ("lr_actor", "lr_critic", "lr_value", "tau", "gamma"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise UserError(f"--{name.replace('_', '-')} must be a positive finite number, got {value}")
        if self.gamma >= 1:
            raise UserError(f"--gamma must be below 1 (a discount factor), got {self.gamma}")
        if self.tau > 1:
            raise UserError(f"--tau must be at most 1 (a soft-update rate), got {self.tau}")
        for name in ("target_noise", "noise_clip", "explore_noise"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise UserError(f"--{name.replace('_', '-')} must be a finite number >= 0, got {value}")
        if self.pairs is not None:
            _positive_int("pairs", self.pairs)
            from coopac import coop

            if coop.get(self.coop).cooperates and self.pairs < 2:  # registered: _check_names ran first
                raise UserError(f"--coop {self.coop} needs at least 2 pairs, got --pairs {self.pairs}")
        if self.actor_delay is not None:
            _positive_int("actor_delay", self.actor_delay)
        if self.checkpoint_every is not None and (self.checkpoint_every < 0):
            raise UserError(f"--checkpoint-every must be >= 0, got {self.checkpoint_every}")
        if not self.seeds:
            raise UserError("--seeds is empty")
        if len(self.seeds) > MAX_SEEDS:
            raise UserError(f"--seeds lists {len(self.seeds)} seeds; at most {MAX_SEEDS} in one run or sweep")
        if len(set(self.seeds)) != len(self.seeds):
            raise UserError(f"--seeds lists a seed twice: {self.seeds}")
        if any(s < 0 or s >= 2**32 for s in self.seeds):
            raise UserError(f"--seeds must be in [0, 2^32), got {self.seeds}")
        if self.batch_size > self.buffer_size:
            raise UserError(f"--batch-size ({self.batch_size}) is larger than --buffer-size ({self.buffer_size})")
        for name in ("hidden", "value_hidden"):
            widths = getattr(self, name)
            if not widths or any(h <= 0 for h in widths):
                raise UserError(f"--{name.replace('_', '-')} must be positive widths, got {widths}")

    def _check_types(self) -> None:
        """Every field has the type its annotation says (a JSON config can hold anything)."""
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            flag = "--method-arg" if f.name == "method_args" else "--" + f.name.replace("_", "-")
            kind = FIELD_KINDS.get(f.name, "str")
            ok = {
                "int": _is_int(value),
                "int?": value is None or _is_int(value),
                "float": _is_number(value),
                "bool": isinstance(value, bool),
                "str": isinstance(value, str),
                "ints": isinstance(value, list) and all(_is_int(v) for v in value),
                "strs": isinstance(value, list) and all(isinstance(v, str) for v in value),
                "dict": isinstance(value, dict)
                and all(isinstance(k, str) and isinstance(v, (str, int, float, bool)) for k, v in value.items()),
            }[kind]
            if not ok:
                raise UserError(f"{flag} (config key {f.name!r}) must be {KIND_TEXT[kind]}, got {value!r}")

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def with_preset(cls, preset: str, **fields) -> Config:
        """A config from ``preset``'s values (``coopac.presets``) for every field not given in ``fields``."""
        from coopac import presets

        return presets.apply(cls(preset=preset, **fields), set(fields))

    @classmethod
    def from_dict(cls, data: dict) -> Config:
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(data) - names
        if unknown:
            raise UserError(f"unknown config keys: {', '.join(sorted(unknown))}")
        return cls(**data)

    @classmethod
    def from_record(cls, data: dict) -> Config:
        """A config as an earlier run recorded it: a field it lacks takes the value that run computed
        (``RECORDED_BEFORE_FIELD``), else its default."""
        return cls.from_dict({**{k: v for k, v in RECORDED_BEFORE_FIELD.items() if k not in data}, **data})

    def run_key(self) -> dict:
        """The fields that define what a run computes (everything but where it is written)."""
        data = self.to_dict()
        data.pop("out")
        return data

    @classmethod
    def stored_run_key(cls, data: dict) -> dict | None:
        """``run_key`` of a config recorded by an earlier run; fields added since take their defaults (they
        did not exist, so the run computed their default). ``None`` when it holds keys this version lacks."""
        try:
            return cls.from_record({**data, "out": "."}).run_key()
        except (UserError, TypeError):
            return None


# The JSON type of each field (flags are parsed to these; a --config file must hold them).
FIELD_KINDS = {
    "imports": "strs",
    "pairs": "int?",
    "actor_delay": "int?",
    "checkpoint_every": "int?",
    "seeds": "ints",
    "hidden": "ints",
    "value_hidden": "ints",
    "method_args": "dict",
    "noise_before_select": "bool",
    **{
        n: "int"
        for n in ("steps", "warmup", "batch_size", "buffer_size", "target_period", "eval_every", "eval_episodes")
    },
    **{
        n: "float"
        for n in ("lr_actor", "lr_critic", "lr_value", "gamma", "tau", "target_noise", "noise_clip", "explore_noise")
    },
}
KIND_TEXT = {
    "int": "an integer",
    "int?": "an integer or null",
    "float": "a number",
    "bool": "true or false",
    "str": "a string",
    "ints": "a list of integers",
    "strs": "a list of strings",
    "dict": "an object of NAME: value",
}


def _is_int(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _positive_int(name: str, value) -> None:
    if not isinstance(value, int) or isinstance(value, bool) or value <= 0:
        raise UserError(f"--{name.replace('_', '-')} must be a positive integer, got {value}")


def parse_seeds(text: str) -> list[int]:
    """``"0,1,2"``, ``"0-4"`` or a mix (``"0-2,7"``)."""
    seeds: list[int] = []
    for part in text.split(","):
        part = part.strip()
        try:
            if "-" in part[1:]:
                lo, hi = part.split("-", 1)
                lo_i, hi_i = int(lo), int(hi)
                if hi_i < lo_i:
                    raise ValueError
                if len(seeds) + hi_i - lo_i + 1 > MAX_SEEDS:
                    raise UserError(
                        f"--seeds {text!r} names more than {MAX_SEEDS} seeds (at most that in one run or sweep)"
                    )
                seeds.extend(range(lo_i, hi_i + 1))
            else:
                seeds.append(int(part))
        except ValueError:
            raise UserError(f"bad --seeds {text!r}: use e.g. 0,1,2 or 0-4") from None
    return seeds


def one_of(names) -> str:
    """``a, b, c or d``: the choices an error message offers."""
    return ", ".join(names[:-1]) + f" or {names[-1]}"
