"""``rnnmpc data``: simulate the pH plant under a multilevel pseudo-random input and write
``time_s,u,y`` (see plant_models.datagen for the sampling convention)."""
from __future__ import annotations

import argparse
import logging

from fmu_controller.cli.progress import Progress
from fmu_controller.errors import InputError
from fmu_controller.fileio import ensure_writable, write_text_atomic
from plant_models.datagen import DataSettings, generate, to_csv_text
from plant_models.errors import PlantInputError
from plant_models.excitation import MultilevelSettings
from plant_models.ph_plant import PhPlantConfig

HELP = "simulate the pH plant under a multilevel pseudo-random input, write time_s,u,y"
log = logging.getLogger(__name__)


def add_arguments(p: argparse.ArgumentParser) -> None:
    d, e = DataSettings(), MultilevelSettings()
    p.add_argument("--out", required=True, help="output CSV file (written atomically)")
    p.add_argument("--samples", type=int, default=d.samples, help=f"number of samples (default {d.samples})")
    p.add_argument("--seed", type=int, default=d.seed, help=f"random seed (default {d.seed})")
    p.add_argument("--ts", type=float, default=d.ts_s, help=f"sample time in s (default {d.ts_s})")
    p.add_argument("--u0", type=float, default=d.u0, help=f"initial steady-state base flow, ml/s (default {d.u0})")
    p.add_argument("--u-low", type=float, default=e.u_low, help=f"lower bound of the input box, ml/s (default {e.u_low})")
    p.add_argument("--u-high", type=float, default=e.u_high, help=f"upper bound of the input box, ml/s (default {e.u_high})")
    p.add_argument("--hold-min", type=int, default=e.hold_min, help=f"shortest hold, samples (default {e.hold_min})")
    p.add_argument("--hold-max", type=int, default=e.hold_max, help=f"longest hold, samples (default {e.hold_max})")
    p.add_argument("--noise-y", type=float, default=d.noise_y, help=f"output noise std/bound, pH (default {d.noise_y})")
    p.add_argument("--noise-u", type=float, default=d.noise_u, help=f"input noise std/bound, ml/s (default {d.noise_u})")
    p.add_argument("--noise-kind", choices=("gaussian", "uniform"), default=d.noise_kind, help="noise distribution")
    p.add_argument("--level", choices=("power", "sqrt", "constant"), default="power", help="tank level model")
    p.add_argument("--quiet", action="store_true", help="no progress display")


def run(args: argparse.Namespace) -> int:
    try:
        settings = DataSettings(
            samples=args.samples, seed=args.seed, ts_s=args.ts, u0=args.u0,
            excitation=MultilevelSettings(u_low=args.u_low, u_high=args.u_high,
                                          hold_min=args.hold_min, hold_max=args.hold_max),
            noise_y=args.noise_y, noise_u=args.noise_u, noise_kind=args.noise_kind)
        cfg = PhPlantConfig(level=args.level)
    except PlantInputError as exc:
        raise InputError(f"invalid option: {exc}") from None
    out = ensure_writable(args.out)  # fail before simulating, not after
    data = generate(settings, cfg, progress=None if args.quiet else Progress("rnnmpc data"))
    write_text_atomic(out, to_csv_text(data))
    log.info("wrote %d samples to %s (u in [%.3f, %.3f] ml/s, y in [%.3f, %.3f] pH)",
             len(data.u), out, data.u.min(), data.u.max(), data.y.min(), data.y.max())
    return 0
