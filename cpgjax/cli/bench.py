"""``cpgjax bench``: engine vs raw physics throughput (and ``--memory``: peak memory vs episode
length). Registered on the root app by :func:`register` (see :mod:`cpgjax.cli`)."""

from __future__ import annotations

import typer
from typer.core import TyperCommand

# The commands import the library (JAX, MuJoCo, matplotlib) inside their bodies: `cpgjax
# --help` and the light commands must start without them (tests/test_cli_startup.py).

#: Options that take several values after one flag: ``--batch 10 100`` = ``--batch 10
#: --batch 100`` (Click options take one value each, so the command line is rewritten).
MULTI_VALUE = ("--robot", "--backend", "--batch", "--memory-seconds")


def expand_multi(args: list[str], flags=MULTI_VALUE) -> list[str]:
    """Rewrite ``--flag a b c`` as ``--flag a --flag b --flag c`` for the multi-value flags."""
    out: list[str] = []
    i = 0
    while i < len(args):
        arg = args[i]
        out.append(arg)
        i += 1
        if arg in flags:
            first = True
            while i < len(args) and not args[i].startswith("-"):
                if not first:
                    out.append(arg)
                out.append(args[i])
                first = False
                i += 1
    return out


class _MultiValueCommand(TyperCommand):
    def parse_args(self, ctx, args):
        return super().parse_args(ctx, expand_multi(list(args)))


def register(app: typer.Typer) -> None:
    app.command("bench", cls=_MultiValueCommand)(bench)


def bench(
    robot: list[str] = typer.Option(None, "--robot", help="robot name (repeat; default: all)"),
    backend: list[str] = typer.Option(
        None, "--backend", help="auto, mjx or native (repeat for several; default: auto)"
    ),
    batch: list[int] = typer.Option(
        None, "--batch", help="batch sizes (repeat or list: --batch 10 100; default: 10 100)"
    ),
    seconds: float = typer.Option(2.0, help="simulated seconds per episode"),
    repeats: int = typer.Option(3, help="steady calls timed per case (best is reported)"),
    nthread: int = typer.Option(None, help="native threads (default: all cores)"),
    impl: str = typer.Option(None, help="MJX implementation for put_model (e.g. warp)"),
    shard: bool = typer.Option(False, help="MJX: shard the batch over all devices"),
    raw: bool = typer.Option(True, help="also time the raw physics baseline (--no-raw: skip)"),
    isolate: bool = typer.Option(False, help="run every case in its own process"),
    memory: bool = typer.Option(
        False,
        "--memory",
        help="peak memory of 2 s vs 20 s episodes (no recording), one process each",
    ),
    memory_seconds: list[float] = typer.Option(
        None, "--memory-seconds", help="episode lengths for --memory (default: 2 20)"
    ),
    partial: str = typer.Option(
        None, help="also rewrite this JSON file after every row (survives a cut-short run)"
    ),
    as_json: bool = typer.Option(False, "--json", help="print one JSON document"),
):
    """Physics steps/s through the engine and through bare MuJoCo/MJX on the same controls."""
    from cpgjax.cli.common import emit_json, user_errors

    @user_errors
    def _run():
        from cpgjax import bench as B
        from cpgjax.physics.engine import BACKENDS
        from cpgjax.physics.robot import list_robots

        robots = list(robot) if robot else list_robots()
        backends = list(backend) if backend else ["auto"]
        for b in backends:
            if b not in BACKENDS:
                raise ValueError(f"unknown backend {b!r}; use one of {', '.join(BACKENDS)}")
        batches = list(batch) if batch else [10, 100]
        if any(b < 1 for b in batches):
            raise ValueError(f"batch sizes must be >= 1, got {batches}")
        if not seconds > 0:
            raise ValueError(f"--seconds must be positive, got {seconds}")
        if repeats < 1:
            raise ValueError(f"--repeats must be >= 1, got {repeats}")

        def progress(case):
            if not as_json:
                typer.echo(
                    f"  {case['robot']} {case['backend']} batch {case['batch']} "
                    f"{case['seconds']:g} s ...",
                    err=True,
                )

        if memory:
            secs = list(memory_seconds) if memory_seconds else [2.0, 20.0]
            result = B.memory_rows(robots, backends, batches[0], secs, progress=progress)
        else:
            result = B.run_bench(
                robots,
                backends,
                batches,
                seconds,
                repeats=repeats,
                nthread=nthread,
                mjx_impl=impl,
                shard=shard,
                raw=raw,
                isolate=isolate,
                progress=progress,
                partial=None if partial is None else B.write_partial(partial),
            )
        if as_json:
            emit_json(result)
        else:
            _print_table(result, memory)

    _run()


def _fmt(x, spec: str) -> str:
    return "-" if x is None else format(x, spec)


def _print_table(result: dict, memory: bool) -> None:
    from rich.console import Console
    from rich.table import Table

    m = result["machine"]
    console = Console()
    if not console.is_terminal:
        console = Console(width=max(console.width, 140))
    # (header, row key, format) of each column; the two modes share the leading four
    lead = [
        ("robot", "robot", "s"),
        ("backend", "backend", "s"),
        ("batch", "batch", "d"),
        ("seconds", "seconds", "g"),
    ]
    if memory:
        title = "peak memory per process, no recording"
        cols = lead + [
            ("wall s", "wall_s", ".2f"),
            ("host MB", "peak_host_mb", ".1f"),
            ("device MB", "peak_device_mb", ".1f"),
        ]
    else:
        title = "physics steps/s: engine vs raw (best of repeats)"
        cols = lead + [
            ("engine steps/s", "engine_steps_per_s", ",.0f"),
            ("raw steps/s", "raw_steps_per_s", ",.0f"),
            ("ratio", "ratio", ".3f"),
            ("compile s", "compile_s", ".2f"),
            ("host MB", "peak_host_mb", ".0f"),
            ("device MB", "peak_device_mb", ".0f"),
        ]
    table = Table(title=title)
    for header, _, _ in cols:
        table.add_column(header, justify="right")
    for r in result["rows"]:
        table.add_row(*(_fmt(r[key], fmt) for _, key, fmt in cols))
    console.print(table)
    console.print(
        f"{m['cpu']}, {m['cores']} cores, load {m['loadavg_at_start']}; jax {m['jax']} "
        f"({m['jax_backend']}, {len(m['devices'])} device(s)), mujoco {m['mujoco']}, "
        f"mjx {m['mujoco_mjx']}"
    )
