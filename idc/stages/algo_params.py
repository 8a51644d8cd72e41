"""The algorithms' typed parameters, built from the config once, at the stage boundary.

:mod:`idc.algos` receives these dataclasses, never the :class:`idc.config.Config`:

* :func:`update_params`: ``algo.*`` -> :class:`idc.algos.rl.actor_critic.UpdateParams` (``idc rl train``);
* :func:`learner_params`: ``irl.rl_*`` -> :class:`idc.algos.rl.actor_critic.LearnerParams` (the IRL loop's
  forward RL, the same update function);
* :func:`trainer_params`: ``algo.*`` / ``rl.*`` -> :class:`idc.algos.rl.trainer.TrainerParams` (the iteration loop).
"""

from __future__ import annotations

from idc.algos.rl.actor_critic import LearnerParams, UpdateParams
from idc.algos.rl.trainer import TrainerParams
from idc.config import Config
from idc.errors import ConfigError

__all__ = ["eval_seeds", "learner_params", "trainer_params", "update_params"]

#: the value coefficient of L_V in both updates (MODEL.md §9 adds L_pi and L_V with weight 1)
VALUE_COEF = 1.0


def update_params(cfg: Config) -> UpdateParams:
    """``idc rl train``'s update: ``algo.name`` (a2c | ppo), ``epochs``, ``minibatches``, ``gamma``,
    ``lmbda``, ``normalize_advantage``, ``entropy_coef``, ``grad_clip``, ``clip_epsilon``."""
    a = cfg.algo
    if a.minibatches < 1 or a.epochs < 1:
        raise ConfigError("algo.minibatches and algo.epochs must be >= 1")
    return UpdateParams(algo=a.name.value, epochs=int(a.epochs), minibatches=int(a.minibatches),
                        gamma=float(a.gamma), lmbda=float(a.lmbda),
                        normalize_advantage=bool(a.normalize_advantage), entropy_coef=float(a.entropy_coef),
                        value_coef=VALUE_COEF, grad_clip=float(a.grad_clip), clip_epsilon=float(a.clip_epsilon))


def learner_params(cfg: Config) -> LearnerParams:
    """The IRL learner (``irl.rl_algo``, ``rl_lr``, ``rl_weight_decay``, ``rl_gamma``, ``rl_lmbda``,
    ``entropy_coef``, ``rl_grad_clip``, ``rl_minibatches``, ``rl_epochs`` (PPO only: A2C makes one pass),
    ``rl_clip_epsilon``, ``policy_hidden``, ``init_log_std``); no advantage normalisation."""
    irl = cfg.irl
    if irl.rl_algo not in ("a2c", "ppo"):
        raise ConfigError(f"irl.rl_algo must be a2c or ppo, got {irl.rl_algo!r}")
    if irl.rl_epochs < 1:
        raise ConfigError(f"irl.rl_epochs must be >= 1, got {irl.rl_epochs}")
    up = UpdateParams(algo=irl.rl_algo, epochs=int(irl.rl_epochs) if irl.rl_algo == "ppo" else 1,
                      minibatches=int(irl.rl_minibatches), gamma=float(irl.rl_gamma), lmbda=float(irl.rl_lmbda),
                      normalize_advantage=False, entropy_coef=float(irl.entropy_coef), value_coef=VALUE_COEF,
                      grad_clip=float(irl.rl_grad_clip), clip_epsilon=float(irl.rl_clip_epsilon))
    return LearnerParams(update=up, hidden=tuple(int(h) for h in irl.policy_hidden),
                         init_log_std=float(irl.init_log_std), lr=float(irl.rl_lr),
                         weight_decay=float(irl.rl_weight_decay))


def trainer_params(cfg: Config) -> TrainerParams:
    """The RL iteration loop: the update (:func:`update_params`), ``algo.frames_per_batch``,
    ``max_iterations``, ``eval_every``, ``stop_at_convergence``, ``convergence_window`` /
    ``convergence_threshold``, the evaluation seeds (``rl.eval_seed``, ``algo.eval_episodes``) and
    ``rl.critic_warmup``, ``collector``, ``keep_best``, ``patience``, ``target_completion``."""
    a, r = cfg.algo, cfg.rl
    if r.collector not in ("single", "multisync"):
        raise ConfigError(f"rl.collector must be 'single' or 'multisync', got {r.collector!r}")
    return TrainerParams(
        update=update_params(cfg), frames_per_batch=int(a.frames_per_batch), max_iterations=int(a.max_iterations),
        eval_seeds=tuple(eval_seeds(cfg)),
        eval_every=int(a.eval_every), critic_warmup=int(r.critic_warmup), collector=str(r.collector),
        keep_best=bool(r.keep_best), patience=None if r.patience is None else int(r.patience),
        target_completion=None if r.target_completion is None else float(r.target_completion),
        stop_at_convergence=bool(a.stop_at_convergence), convergence_window=int(a.convergence_window),
        convergence_threshold=float(a.convergence_threshold))


def eval_seeds(cfg: Config) -> list[int]:
    """The seeds of the ``algo.eval_episodes`` deterministic evaluation episodes (``rl.eval_seed``)."""
    return [int(cfg.rl.eval_seed) * 1000 + j for j in range(int(cfg.algo.eval_episodes))]
