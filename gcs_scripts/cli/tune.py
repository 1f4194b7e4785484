"""`aftc tune`: the paper's ESA gain tuner (Appendix C) on the SMC step responses.

Writes a gains file (the JSON of firmware_py/data/gains/, for `--gains FILE`) with c, k
from the ESA and ki, phi, integ_max from --base. A checkpoint is written atomically after
every iteration; `--resume` continues from it (its settings, not the command line's) and
ends with the result of an uninterrupted run. `--compare` also runs differential
evolution and random search on the same flight budget, and flies the paper's scenarios
with the tuned gains, Table II and the default (docs/tuning.md).
"""
from __future__ import annotations

import argparse
import sys
import time
from dataclasses import fields
from pathlib import Path

from firmware_py.errors import UserError
from gcs_scripts.cli.arg_types import count, non_negative, number, positive
from gcs_scripts.cli.fly import ProgressBar
from gcs_scripts.research.executors import add_executor_options, executor_from

# (option, EsaParams field, type, help)
ESA_OPTIONS = (
    ("--herbivores", "herbivores", "count", "initial herd"),
    ("--carnivores", "carnivores", "count", "initial pack"),
    ("--initial-health", "health0", "float", "health of every new individual"),
    ("--life", "life", "count", "moves (iterations) an individual lives"),
    ("--health-threshold", "health_threshold", "float", "health needed to breed"),
    ("--death-health", "death_health", "float", "an individual dies below this health"),
    ("--aug-a", "aug_a", "float", "herbivore health factor when it eats (AugA)"),
    ("--dec-a", "dec_a", "float", "herbivore health factor when it does not (DecA)"),
    ("--dec", "dec", "float", "herbivore health factor after escaping an attack (Dec)"),
    ("--aug", "aug", "float", "carnivore health factor when it eats (Aug)"),
    ("--dec-p", "dec_p", "float", "carnivore health factor when it does not (DecP)"),
    ("--eps-f", "eps_f", "float", "fitness that feeds a herbivore even at a worse location (EpsF)"),
    ("--min-population", "min_population", "count", "an environment is exhausted below this herd"),
    ("--max-herd", "max_herd", "count", "carrying capacity of an environment (not in the paper)"),
    ("--max-pack", "max_pack", "count", "most carnivores per environment (not in the paper)"),
    ("--escape-steps", "escape_steps", "float", "length of an escape in steps (not in the paper)"),
)


def _channel_values(n: int, what: str):
    """CH:v1:...:vn with CH one of z, phi, theta, psi, values finite."""
    def parse(text: str):
        from gcs_scripts.research.tuning import CHANNELS
        parts = text.split(":")
        if len(parts) != n + 1 or parts[0] not in CHANNELS:
            raise argparse.ArgumentTypeError(f"expected CH:{what} with CH one of {', '.join(CHANNELS)}: {text!r}")
        return parts[0], tuple(number(p) for p in parts[1:])
    return parse


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add `tune` to the `aftc` sub-command parsers; sets func=run."""
    from gcs_scripts.research.esa import EsaParams
    from gcs_scripts.research.tuning import StepSettings, TuneConfig
    p = subparsers.add_parser("tune", help="tune the SMC gains c, k with the paper's ESA",
                              description=__doc__.split("\n\n")[0] + " " + __doc__.split("\n\n")[1].replace("\n", " "))
    p.add_argument("--out", required=True, metavar="FILE.json", help="gains file to write")
    p.add_argument("--checkpoint", metavar="FILE", help="checkpoint (default: OUT with .ckpt.json)")
    p.add_argument("--resume", action="store_true", help="continue the run saved in the checkpoint")
    p.add_argument("--seed", type=count, default=0)
    p.add_argument("--base", default="default", metavar="NAME|FILE",
                   help="gain set giving ki, phi, integ_max and the gains of the channels not flown (default: default)")
    e = p.add_argument_group("ESA (paper's Appendix C defaults)")
    d = EsaParams()
    for opt, name, kind, text in ESA_OPTIONS:
        e.add_argument(opt, dest=name, type=count if kind == "count" else non_negative,
                       default=getattr(d, name), help=f"{text} (default {getattr(d, name):g})")
    e.add_argument("--bounds", type=_channel_values(4, "CMIN:CMAX:KMIN:KMAX"), action="append", default=[],
                   metavar="CH:CMIN:CMAX:KMIN:KMAX", help="environment box, e.g. phi:0.2:10:0.2:10; repeatable")
    e.add_argument("--steps", type=_channel_values(2, "SC:SK"), action="append", default=[],
                   metavar="CH:SC:SK", help="step sizes of an environment; repeatable")
    e.add_argument("--attack", type=_channel_values(1, "D"), action="append", default=[],
                   metavar="CH:D", help="attack distance of an environment; repeatable")
    t = TuneConfig.__dataclass_fields__
    e.add_argument("--max-iter", type=count, default=t["max_iter"].default, help="most iterations (default %(default)s)")
    e.add_argument("--patience", type=count, default=t["patience"].default,
                   help="stop after this many iterations without progress (default %(default)s)")
    e.add_argument("--tol", type=non_negative, default=t["tol"].default,
                   help="progress: growth of the sum of the four best fitnesses (default %(default)s)")
    s = p.add_argument_group("step response (the paper's: z +1 m, phi = theta = psi = 0.3 rad at t = 1 s)")
    ds = StepSettings()
    s.add_argument("--duration", type=positive, default=ds.duration_s, metavar="S", help="default %(default)s s")
    s.add_argument("--control-hz", type=positive, default=ds.control_hz, help="default %(default)s")
    s.add_argument("--physics-substeps", type=count, default=ds.substeps,
                   help="RK4 steps per control period (default %(default)s)")
    add_executor_options(p.add_argument_group("where the flights run"),
                         "none: each batch on this process's cores")
    c = p.add_argument_group("comparison")
    c.add_argument("--compare", action="store_true",
                   help="then DE and random search on the same budget, and the paper's scenarios")
    c.add_argument("--figure", metavar="PNG", default="docs/figures/tuning_convergence.png",
                   help="convergence plot of --compare (default %(default)s)")
    c.add_argument("--report", metavar="MD", help="write --compare's tables here (else printed)")
    p.set_defaults(func=run, tune_parser=p)
    return p


def config_from(args):
    """TuneConfig from the options; a bad value is a UserError."""
    from gcs_scripts.research import esa
    from gcs_scripts.research.tuning import CHANNELS, PAPER_ENVIRONMENTS, StepSettings, TuneConfig
    from firmware_py.core.config import load_gains
    try:
        base = load_gains(args.base)
        params = esa.EsaParams(**{f.name: getattr(args, f.name) for f in fields(esa.EsaParams)})
        envs = {e.name: e for e in PAPER_ENVIRONMENTS}
        for ch, (c0, c1, k0, k1) in args.bounds:
            envs[ch] = esa.Environment(ch, (c0, k0), (c1, k1), envs[ch].step, envs[ch].attack)
        for ch, st in args.steps:
            envs[ch] = esa.Environment(ch, envs[ch].lo, envs[ch].hi, st, envs[ch].attack)
        for ch, (dist,) in args.attack:
            envs[ch] = esa.Environment(ch, envs[ch].lo, envs[ch].hi, envs[ch].step, dist)
        if args.physics_substeps < 1:
            raise ValueError("--physics-substeps must be >= 1")
        return TuneConfig(base, params, tuple(envs[ch] for ch in CHANNELS),
                          StepSettings(args.duration, 1.0, args.control_hz, args.physics_substeps),
                          args.seed, args.max_iter, args.patience, args.tol)
    except (ValueError, OSError) as err:
        raise UserError(str(err)) from None


class TuneProgress(ProgressBar):
    """The mission bar's drawing, with the tuner's line: iteration, flights, best fitness."""

    def line(self, current: int, total: int, reached: int, t: float | None) -> str:
        filled = self.WIDTH * min(current, total) // max(total, 1)
        best = "-" if t is None else f"{t:.4f}"
        return (f"tune [{'#' * filled}{'.' * (self.WIDTH - filled)}] iteration {current}/{total}, "
                f"{reached} flights, best fitness {best}")


def run(args) -> int:
    from gcs_scripts.research import tuning
    out = Path(args.out)
    if out.suffix != ".json":
        raise UserError(f"--out must end in .json (load_gains reads FILE.json): {out}")
    ckpt = Path(args.checkpoint) if args.checkpoint else out.with_suffix(".ckpt.json")
    if args.resume:
        try:
            cfg, st = tuning.load_checkpoint(ckpt)
        except (ValueError, OSError) as err:
            raise UserError(f"cannot resume from {ckpt}: {err}") from None
    else:
        cfg = config_from(args)
        st = tuning.start(cfg)
    bar = TuneProgress()

    def show(s) -> None:
        bar.update(s.iteration, cfg.max_iter, s.flights, None if s.best is None else sum(s.best[2]))

    t0 = time.perf_counter()
    try:
        show(st)
        with executor_from(args, local_by_default=False, preload=("gcs_scripts.research.tuning",)) as executor:
            result = tuning.run(cfg, st, ckpt, on_iteration=show, executor=executor)
    except KeyboardInterrupt:
        print(f"aftc tune: interrupted after iteration {st.iteration}; continue with --resume"
              f" (checkpoint {ckpt})", file=sys.stderr)
        return 130
    finally:
        bar.close()
    wall = time.perf_counter() - t0
    gains = tuning.tuned_gains(result, cfg.base, out.stem,
                               note=f"aftc tune: ESA seed {cfg.seed}, {result.flights} flights, total step "
                                    f"fitness {result.total:.4f}; ki, phi, integ_max from {cfg.base.name}")
    tuning.write_gains(out, gains)
    print(f"gains written to {out}: c = {_v(result.c)}, k = {_v(result.k)} | fitness {_v(result.fitness)}"
          f" (total {result.total:.4f}) | {result.iterations} iterations, {result.flights} flights,"
          f" {wall:.1f} s")
    if args.compare:
        text = tuning.compare(cfg, result, wall, out, Path(args.figure))
        if args.report:
            from firmware_py.files import write_atomic
            write_atomic(Path(args.report), text)
        else:
            print(text)
    return 0


def _v(a) -> str:
    return "[" + ", ".join(f"{x:.4g}" for x in a) + "]"
