"""The allowed values of the config's numbers: one :class:`Rule` per numeric field, declared beside the field
with :func:`num` in :mod:`idc.config`, and the rules between keys (:data:`CROSS_RULES`).

``lr: float = num(POS, 1e-4)`` is a dataclass field whose metadata holds its rule; :func:`declared_rules`
collects them (``idc.config.RULES``), :func:`check_values` applies them to a converted config and
tools/gen_config_reference.py prints them in docs/CONFIG.md. :func:`validate_cross` checks the rules
between keys. Every violation is a one-line :class:`~idc.errors.ConfigError` (exit 2) naming the key, the
value and what is valid, raised when the config is composed, before any stage starts.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from idc.errors import ConfigError


def _bound(x) -> str:
    """A bound as written: whole numbers in full (a seed's 2**63 - 1), others with ``:g``."""
    return str(int(x)) if float(x).is_integer() else f"{x:g}"


@dataclass(frozen=True)
class Rule:
    """The allowed values of one numeric config leaf: finite, within ``[lo, hi]`` (``lo_open``/``hi_open``
    exclude the bound), a whole number if ``integer``. A list or dict leaf applies it to every element; a
    ``None`` of an ``Optional`` leaf is always allowed."""

    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    integer: bool = False

    def describe(self) -> str:
        if self.lo is not None and self.hi is not None:
            text = f"in {'(' if self.lo_open else '['}{_bound(self.lo)}, {_bound(self.hi)}{')' if self.hi_open else ']'}"
        elif self.lo is not None:
            text = f"{'>' if self.lo_open else '>='} {_bound(self.lo)}"
        elif self.hi is not None:
            text = f"{'<' if self.hi_open else '<='} {_bound(self.hi)}"
        else:
            text = "a finite number"
        if self.integer and self.lo is not None and self.hi is not None and self.hi - self.lo <= 2:
            values = [_bound(v) for v in range(int(self.lo), int(self.hi) + 1)]
            return " or ".join([", ".join(values[:-1]), values[-1]])
        if self.integer:
            return f"{text} (a whole number)"
        return text if text == "a finite number" else f"{text} (finite)"

    def allows(self, v) -> bool:
        import math

        if isinstance(v, bool) or not isinstance(v, (int, float)):
            return False
        if isinstance(v, float) and not math.isfinite(v):  # an int is finite (and may exceed a float)
            return False
        if self.integer and v != int(v):
            return False
        if self.lo is not None and (v <= self.lo if self.lo_open else v < self.lo):
            return False
        return not (self.hi is not None and (v >= self.hi if self.hi_open else v > self.hi))


COUNT = Rule(lo=1, integer=True)  # a count: 1, 2, ...
COUNT0 = Rule(lo=0, integer=True)  # 0, 1, ... (0 = off / none)
SEED_MAX = 2**63 - 1  # a signed 64-bit integer: int64 columns and tensors hold it, torch and numpy seed with it
SEED = Rule(lo=0, hi=SEED_MAX, integer=True)
POS = Rule(lo=0, lo_open=True)  # > 0: durations, masses, lengths, learning rates
NONNEG = Rule(lo=0)  # >= 0: weights, clearances, penalties
FRACTION = Rule(lo=0, hi=1)  # [0, 1]: rates, discount factors
REAL = Rule()  # any finite number: biases, the parameter dicts of the baselines
COORD = Rule(lo=-1.0e4, hi=1.0e4)  # a scene coordinate [m]: the bound of recorded tracks (idc.data.ethucy.COORD_MAX)
LOG_STD = Rule(lo=-20, hi=5)  # a policy's log sigma: sigma in [2e-9, 148] (its actions are of order 1)


def num(rule: Rule, default: Any = dataclasses.MISSING, *, factory: Any = dataclasses.MISSING):
    """A numeric config field and its allowed values, in one declaration: ``lr: float = num(POS, 1e-4)``,
    ``hidden: List[int] = num(COUNT, factory=lambda: [128])``. The rule is the field's metadata ``"rule"``;
    :data:`RULES` collects them, :func:`validate_values` checks them, docs/CONFIG.md prints them."""
    return field(default=default, default_factory=factory, metadata={"rule": rule})


def declared_rules(schema, prefix: str = "") -> dict[str, Rule]:
    """The :func:`num` rule of every field of the config dataclass ``schema`` and its sections, by dotted key."""
    import typing

    out: dict[str, Rule] = {}
    hints = typing.get_type_hints(schema)
    for f in dataclasses.fields(schema):
        if dataclasses.is_dataclass(hints[f.name]):
            out.update(declared_rules(hints[f.name], f"{prefix}{f.name}."))
        elif "rule" in f.metadata:
            out[f"{prefix}{f.name}"] = f.metadata["rule"]
    return out


def check_values(cfg, rules: dict[str, Rule]) -> None:
    """Check every numeric leaf of the config ``cfg`` against ``rules`` (dotted key -> rule); the first bad
    value is a one-line :class:`ConfigError` naming the key, the allowed range and the value."""

    def elements(key: str, v):
        if isinstance(v, dict):
            for k, x in v.items():
                yield from elements(f"{key}.{k}", x)
        elif isinstance(v, (list, tuple)):
            for i, x in enumerate(v):
                yield from elements(f"{key}[{i}]", x)
        elif v is not None:
            yield key, v

    for key, rule in rules.items():
        value = cfg
        for part in key.split("."):
            value = getattr(value, part)
        for where, v in elements(key, value):
            if not rule.allows(v):
                raise ConfigError(f"{where} must be {rule.describe()}, got {v!r}")


#: The rules between numeric keys that :func:`validate_cross` checks, as docs/CONFIG.md lists them.
CROSS_RULES: tuple[str, ...] = (
    ("`algo.frames_per_batch` is a multiple of `algo.num_envs` (with `rl.collector=multisync`: of 2 x "
     "(`algo.num_envs` // 2), the two workers' envs)"),
    "`algo.minibatches` <= `algo.frames_per_batch`",
    "`seed` <= 9223372036854775 with `rl.collector=multisync` (worker torch seeds seed x 1000 + 17 + worker)",
    "`crowd.v_init_min` <= `crowd.v_init_max` (`crowd=random_walk`)",
    ("`irl.rl_minibatches` <= the frames of one IRL learner update, `irl.rl_steps` x (len(`goed.scenes`) x "
     "`irl.goed_envs` + `irl.te_envs`)"),
    "`irl.sampler_min_std` <= `irl.sampler_max_std`",
    "`irl.bc_frames` >= 1 and `irl.bc_epochs` >= 1 while `irl.bc_rounds` > 0",
    "`eval.figure_episode` < `eval.repeats`",
)


def validate_cross(cfg) -> None:
    """The rules between numeric keys, :data:`CROSS_RULES` (each key's own range is its :func:`num` rule): the
    first broken one is a one-line :class:`ConfigError` naming the keys, their values and what is valid."""
    a, r = cfg.algo, cfg.rl
    # idc rl train: torchrl's Collector gives (B, frames_per_batch / B) batches of the algo.num_envs envs
    # (idc.algos.rl.trainer.make_collector); the multisync collector runs 2 workers of num_envs // 2 envs each
    unit = a.num_envs if r.collector != "multisync" else 2 * max(1, a.num_envs // 2)
    what = f"algo.num_envs={a.num_envs}" if r.collector != "multisync" else \
        f"2 x {unit // 2} worker envs (rl.collector=multisync, algo.num_envs={a.num_envs})"
    if a.frames_per_batch % unit:
        raise ConfigError(f"algo.frames_per_batch={a.frames_per_batch} must be a multiple of {what} "
                          f"(valid: {unit}, {2 * unit}, {3 * unit}, ...)")
    if a.minibatches > a.frames_per_batch:  # torch.randperm(n).chunk(k) makes fewer than k steps when n < k
        raise ConfigError(f"algo.minibatches={a.minibatches} must be <= algo.frames_per_batch="
                          f"{a.frames_per_batch} (one frame per minibatch at least)")
    if r.collector == "multisync":  # worker torch seeds seed·1000 + 17 + worker (idc.stages.rl_setup)
        top = (SEED_MAX - 18) // 1000
        if cfg.seed > top:
            raise ConfigError(f"seed must be in [0, {top}] with rl.collector=multisync (its workers' torch seeds "
                              f"are seed x 1000 + 17 + worker), got {cfg.seed}")
    if cfg.crowd.kind.value == "random_walk" and cfg.crowd.v_init_min > cfg.crowd.v_init_max:
        raise ConfigError(f"crowd.v_init_min={cfg.crowd.v_init_min} must be <= crowd.v_init_max="
                          f"{cfg.crowd.v_init_max} (initial speeds are drawn in between)")
    irl = cfg.irl
    # the IRL learner updates on every env's (B_i, rl_steps) batch at once (idc.algos.irl.forward_rl.forward_rl)
    frames = irl.rl_steps * (len(cfg.goed.scenes) * irl.goed_envs + irl.te_envs)
    if irl.rl_minibatches > frames:
        raise ConfigError(f"irl.rl_minibatches={irl.rl_minibatches} must be <= the {frames} frames of one IRL "
                          f"learner update (irl.rl_steps={irl.rl_steps} x ({len(cfg.goed.scenes)} GOED scenes x "
                          f"irl.goed_envs={irl.goed_envs} + irl.te_envs={irl.te_envs}))")
    if not irl.sampler_min_std <= irl.sampler_max_std:
        raise ConfigError(f"irl.sampler_min_std={irl.sampler_min_std} must be <= irl.sampler_max_std="
                          f"{irl.sampler_max_std}")
    if irl.bc_rounds > 0:
        for key in ("bc_frames", "bc_epochs"):
            if getattr(irl, key) < 1:
                raise ConfigError(f"irl.{key} must be >= 1 when irl.bc_rounds={irl.bc_rounds} > 0 (the warm "
                                  f"start), got {getattr(irl, key)}")
    e = cfg.eval
    if e.figure_episode >= e.repeats:
        raise ConfigError(f"eval.figure_episode={e.figure_episode} must be < eval.repeats={e.repeats} "
                          f"(an episode index: 0 to {e.repeats - 1})")
