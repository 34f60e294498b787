"""``krang-env reproduce``: regenerate every study of section 4 of the report "Towards Stable Balancing".

Usage::

    python -m krang_env.studies.reproduce --out DIR [--quick] [--only 4.2 4.7 ...]

Writes one or more PNG figures per study into ``DIR`` and ``DIR/report.md``, which puts the
report's stated findings beside the numbers measured by this run. Batched studies (gain sweeps,
region of attraction, noise) run through the Rust :func:`krang_env._core.rollout`; single runs
through :func:`krang_env.simulate`. ``--quick`` shortens horizons and sweeps (for the tests).
"""

from __future__ import annotations

import os
import platform
import sys
from collections.abc import Sequence
from typing import Callable, Optional

from krang_env._core import MAX_NUM_THREADS
from krang_env.arguments import ArgumentParser
from krang_env.checks import check_count
from krang_env.control.settling import settling_time
from krang_env.multisection import multisection
from krang_env.outputs import check_folder, staged_outputs

from .common import Context, Section, Timer, fmt  # noqa: F401

__all__ = ["STUDIES", "main", "multisection", "run", "settling_time"]


def _studies() -> dict[str, tuple[str, Callable[[Context], Section]]]:
    from . import errors, gains, latency, noise, response, roa

    return {
        "4.1": ("uncontrolled swing", response.study_4_1),
        "4.2": ("impulse responses", response.study_4_2),
        "4.3": ("current saturation", response.study_4_3),
        "4.4": ("discrete control period", response.study_4_4),
        "4.4-delay": ("the control period with a one-period delay (beyond the report)", latency.study_4_4_delay),
        "4.5": ("K_P / K_D sweeps", gains.study_4_5),
        "4.6": ("gain mesh over I and l", gains.study_4_6),
        "4.7": ("region of attraction", roa.study_4_7),
        "4.8": ("modelling errors", errors.study_4_8),
        "4.9": ("measurement noise", noise.study_4_9),
        "4.9.1": ("Kalman filter", noise.study_4_9_1),
    }


#: The figures' file names: every file of this pattern in the output folder is the command's.
FIGURES = "fig_*.png"

#: Study keys in report order.
STUDIES = ("4.1", "4.2", "4.3", "4.4", "4.4-delay", "4.5", "4.6", "4.7", "4.8", "4.9", "4.9.1")


def _resolve(only: Optional[Sequence[str]]) -> list[str]:
    """Maps ``--only`` keys to studies; a subsection key (4.5.1, 4.8.4) selects its study."""
    if not only:
        return list(STUDIES)
    chosen = set()
    for key in only:
        key = key.strip()
        if key in STUDIES:
            chosen.add(key)
            continue
        parent = ".".join(key.split(".")[:2])
        if key.startswith("4.9.1"):
            chosen.add("4.9.1")
        elif parent in STUDIES and len(key.split(".")) == 3:
            chosen.add(parent)
        else:
            raise ValueError(f"--only: unknown study {key!r}; choose from {', '.join(STUDIES)}")
    return [k for k in STUDIES if k in chosen]


def run(
    out: str,
    *,
    quick: bool = False,
    only: Optional[Sequence[str]] = None,
    threads: int = 2,
    log: Callable[[str], None] = print,
) -> list[Section]:
    """Runs the selected studies, writes the figures and ``report.md`` to ``out`` and returns
    the sections.

    The arguments and ``out`` (a folder, created if missing) are checked before any study
    runs. The files are written into a new folder beside ``out`` and moved into it only once
    every study has run, so that an error or Ctrl-C leaves ``out`` as it was; the figures and
    the report of an earlier run that this run did not write (other ``--only`` studies) are
    removed then, so that ``out`` holds this run's results and nothing stale.

    Raises:
        ValueError: a bad argument or an ``out`` that cannot be written (``OutputError``).
    """
    chosen = _resolve(only)
    check_count("threads", threads, 1, MAX_NUM_THREADS)
    target = check_folder(out, "--out")
    total = Timer()
    studies = _studies()
    known = ["report.md", *(p.name for p in target.glob(FIGURES))] if target.is_dir() else []
    with staged_outputs(target, known) as staging:
        ctx = Context(out=str(staging), quick=quick, threads=threads)
        sections = []
        for key in chosen:
            name, fn = studies[key]
            timer = Timer()
            sec = fn(ctx)
            sec.seconds = timer()
            sections.append(sec)
            log(f"[{key}] {name}: {sec.seconds:.2f} s")
        elapsed = total()
        _write_report(ctx, sections, elapsed, out)
    log(f"reproduce: {len(sections)} studies in {elapsed:.1f} s -> {os.path.join(out, 'report.md')}")
    return sections


def _shown_path(path: str) -> str:
    """``path`` relative to the working directory when it lies inside it (no home paths)."""
    rel = os.path.relpath(os.path.abspath(path))
    return rel if not rel.startswith("..") else os.path.basename(os.path.normpath(path))


def _write_report(ctx: Context, sections: list[Section], elapsed: float, out: str) -> None:
    lines = (
        [
            '# Reproduction of section 4 of "Towards Stable Balancing" with krang-env',
            "",
            "Generated by `python -m krang_env.studies.reproduce --out "
            f"{_shown_path(out)}{' --quick' if ctx.quick else ''}`. "
            'Every number under "We measure" and in the tables was computed by that run; numbers under '
            '"The report says" are quoted from Towards Stable Balancing ("the report"). Angles are in '
            "degrees, everything else SI.",
            "",
            f"Model: the wheeled inverted pendulum of the report's eqs. 13-19 with the listing's parameters "
            f"(M = {fmt(ctx.params.wheel_mass)} kg, m = {fmt(ctx.params.body_mass, 5)} kg, I = "
            f"{fmt(ctx.params.body_inertia)} kg m^2, l = {fmt(ctx.params.com_height)} m, b = "
            f"{fmt(ctx.params.viscous_friction)}, K_f = {fmt(ctx.params.torque_per_amp)} N m/A, r = "
            f"{fmt(ctx.params.wheel_radius)} m, eta = {fmt(ctx.params.gear_ratio)}), integrated by RK4 with "
            "1 ms substeps; u = -K s is computed every control period (2 ms unless stated) and held. "
            "Gains follow the python-control convention u = -K s, so the balance gains are negative as in "
            "the report.",
            "",
            f"Run: {'quick mode, ' if ctx.quick else ''}{elapsed:.1f} s in total on "
            f"{platform.machine()} with {ctx.threads} rollout threads ("
            + ", ".join(f"{s.key}: {s.seconds:.1f} s" for s in sections)
            + ").",
            "",
            "## Key results",
            "",
        ]
        + [f"- {line}" for line in ctx.key_numbers]
        + [
            "",
            "## Inconsistencies in the report that this reproduction addresses",
            "",
            "- Region of attraction: the text says 21.8 deg, Figure 12's caption 11.2/11.3 deg (4.7 says "
            "which setup gives which).",
            f"- Gains: the 'optimum' K_P 400 / K_D 134 of 4.5 is not the 4.2 LQR gain "
            f"({fmt(-ctx.K[0], 5)} / {fmt(-ctx.K[1], 4)}); 4.5 and 4.8.4 say what it matches.",
            "- 4.8.4: the report's steady-state u and xdot are not in the ratio b / K_f that every steady "
            "state of the model has.",
            "",
        ]
    )
    for sec in sections:
        lines.append(sec.markdown(2))
    with open(os.path.join(ctx.out, "report.md"), "w", encoding="utf-8") as fh:
        fh.write("\n".join(lines) + "\n")


def main(argv: Optional[Sequence[str]] = None) -> int:
    parser = ArgumentParser(
        prog="krang-env reproduce",
        description='Regenerate the studies of section 4 of the report "Towards Stable Balancing" as figures and '
        "a report.md that compares the report's findings with ours.",
    )
    parser.add_argument(
        "--out",
        required=True,
        help="output directory (created if missing); its figures and report.md are replaced by this run's",
    )
    parser.add_argument("--quick", action="store_true", help="fewer sweep points and shorter horizons (for tests)")
    parser.add_argument("--only", nargs="+", metavar="STUDY", help=f"run only these studies ({', '.join(STUDIES)})")
    parser.add_argument("--threads", type=int, default=2, help=f"rollout threads, 1 to {MAX_NUM_THREADS} (default 2)")
    args = parser.parse_args(argv)
    from krang_env.arguments import USER_ERRORS, user_error

    try:
        check_count("--threads", args.threads, 1, MAX_NUM_THREADS)
        run(args.out, quick=args.quick, only=args.only, threads=args.threads)
    except USER_ERRORS as err:
        return user_error(parser.prog, err)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
