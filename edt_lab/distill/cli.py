"""The command line of the distillation: ``python distill.py --scenario saturated --seed 0``.

    python distill.py --scenario NAME [--rounds 6] [--episodes 32] [--beta-decay 0.5] [--epochs 30]
                      [--seed 0] [--work runs/distill/NAME-s0] [--critic-warmup 245760]
                      [--mppi-option KEY=VALUE ...]

Runs (or resumes, same arguments) the DAgger rounds of :mod:`edt_lab.distill.dagger` in ``--work`` (the round
files, ``settings.json``, ``progress.json``), then saves the best round's student as a ``train.py`` run in
``--work/run`` (``model.zip``, ``model.json``, ``model_vecnormalize.npz``; refused if it exists).  Every
argument, ``settings.json`` and every round file already in ``--work`` are checked before any labelling (a
defect is one line, exit status 2), and the work folder is locked: a second distillation into it fails at
once.  Evaluate the run with ``edt-eval env --scenario NAME --policy WORK/run/model.zip``; fine-tune it with PPO:
``python train.py --resume WORK/run/model.zip --trust-checkpoint --timesteps N --out OUT`` (the bundle is this
command's own output, hence trusted for SB3's full load).
"""

from __future__ import annotations

import shlex
import sys
from pathlib import Path

from edt_lab._cli import ArgumentParser, UserError, parse_key_values, positive_int, run_command
from edt_lab._io import check_output_folder, holds_files, lock_folder

__all__ = ["build_parser", "main"]

PROG = "distill.py"


def build_parser() -> ArgumentParser:
    from edt_lab.distill.dagger import DaggerSettings

    d = DaggerSettings("saturated")
    p = ArgumentParser(prog=PROG, description=__doc__.splitlines()[0])
    p.add_argument("--scenario", required=True, help="a deterministic scenario of edt_gym.scenarios")
    p.add_argument("--rounds", type=positive_int, default=d.rounds, help="DAgger rounds")
    p.add_argument("--episodes", type=positive_int, default=d.episodes, help="episodes per round")
    p.add_argument("--beta-decay", type=float, default=d.beta_decay, help="planner share of round r: decay**r")
    p.add_argument("--epochs", type=positive_int, default=d.epochs, help="fitting passes over the data per round")
    p.add_argument("--batch-size", type=positive_int, default=d.batch_size)
    p.add_argument("--learning-rate", type=float, default=d.learning_rate)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--validation-episodes", type=positive_int, default=d.validation_episodes)
    p.add_argument("--work", default=None, help="folder of the rounds (default runs/distill/NAME-sSEED)")
    p.add_argument("--critic-warmup", type=int, default=245_760, help="PPO steps with the actor frozen (0: none)")
    p.add_argument("--mppi-option", nargs="*", default=[], metavar="KEY=VALUE", help="MPPI options (registry)")
    return p


def _one_line(e: BaseException) -> str:
    return " ".join(str(e).split())


def _work(args) -> int:
    from edt_lab.distill.dagger import DaggerSettings, export_run, run_dagger

    try:
        settings = DaggerSettings(
            scenario=args.scenario,
            rounds=args.rounds,
            episodes=args.episodes,
            beta_decay=args.beta_decay,
            epochs=args.epochs,
            batch_size=args.batch_size,
            learning_rate=args.learning_rate,
            seed=args.seed,
            validation_episodes=args.validation_episodes,
            mppi_options=parse_key_values(args.mppi_option, "--mppi-option"),
        ).check()
        if args.critic_warmup < 0:
            raise ValueError(f"--critic-warmup must be >= 0, got {args.critic_warmup}")
        from baselines.registry import make_policy
        from edt_gym import scenarios

        config = scenarios.get(settings.scenario).config
        try:
            make_policy("mppi", config, seed=settings.seed, **settings.mppi_options)  # bad options fail now
        except TypeError as e:
            raise ValueError(f"--mppi-option: {e}") from None
        work = check_output_folder(
            Path("runs") / "distill" / f"{settings.scenario}-s{settings.seed}" if args.work is None else args.work,
            "--work",
        )
        out = work / "run"
        check_output_folder(out, "--work's run folder")
        if holds_files(out):
            raise ValueError(f"{str(out)!r} already holds a run; remove it or give another --work")
        try:
            work.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise ValueError(f"cannot create --work {str(work)!r}: {e.strerror}") from None
        lock = lock_folder(work, "--work")
    except ValueError as e:
        raise UserError(_one_line(e)) from None
    command = shlex.join([PROG, *sys.argv[1:]])
    with lock:  # held through the rounds and the export (run_dagger's own lock of the folder is this one)
        try:
            record = run_dagger(settings, work)
        except ValueError as e:
            raise UserError(_one_line(e)) from None
        path = export_run(settings, record, out, command, args.critic_warmup)
    print(f"{PROG}: best round {record['best_round']}; saved {path}")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()

    def work() -> int:
        return _work(parser.parse_args(argv))

    return run_command(PROG, work)
