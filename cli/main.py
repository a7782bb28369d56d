"""The `reach` command. Subcommands load lazily so that `reach info` never pays for torch."""

from __future__ import annotations

import importlib
import os
import sys

import click

from reach import __version__
from reach.cli.progress import install_logging
from reach.core.errors import ReachError

# name -> (module, attribute, one-line help). Help is here so `reach --help` imports nothing.
COMMANDS = {
    "protocol": ("reach.cli.capture_cmd", "protocol", "Make protocols of planned goal pairs."),
    "capture": ("reach.cli.capture_cmd", "capture", "Record takes from a sensor, a replay or a simulated actor."),
    "import": ("reach.cli.capture_cmd", "import_cmd", "Bring NTU RGB+D or KinectReader recordings into a session."),
    "info": ("reach.cli.capture_cmd", "info", "List a session's takes, or their tracking quality."),
    "strip-colour": ("reach.cli.colour_cmd", "strip_colour_cmd", "Remove a session's colour video before sharing it."),
    "label": ("reach.cli.label_cmd", "label", "Propose, review, correct and show take labels."),
    "markers": ("reach.cli.markers_cmd", "markers", "Print the object's ArUco markers at true size."),
    "export-video": (
        "reach.cli.markers_cmd",
        "export_video",
        "Write a take's colour video with the skeleton and box drawn over it.",
    ),
    "build-dataset": (
        "reach.cli.dataset_cmd",
        "build_dataset",
        "Clean, resample and convert labelled takes into a dataset.",
    ),
    "train": ("reach.cli.model_cmd", "train", "Train the goal-conditioned WGAN on a dataset."),
    "sample": ("reach.cli.model_cmd", "sample", "Generate motions for goal pairs and export them."),
    "evaluate": ("reach.cli.evaluate_cmd", "evaluate", "Measure a trained model against held-out takes."),
    "ablate": ("reach.cli.evaluate_cmd", "ablate", "Train and evaluate the paper's ablations side by side."),
    "demo": ("reach.cli.demo_cmd", "demo", "Run the whole pipeline end to end on a simulated lab session."),
    "studio": ("reach.cli.studio_cmd", "studio", "Label and review takes in a browser."),
    "bench": ("reach.cli.bench_cmd", "bench", "Print speed and memory figures."),
    "denoise": ("reach.cli.denoise_cmd", "denoise", "Denoise and in-paint takes by the trained model or a filter."),
}


class LazyGroup(click.Group):
    def list_commands(self, ctx):
        return [name for name, (mod, _, _) in COMMANDS.items() if _module_exists(mod)]

    def get_command(self, ctx, name):
        if name not in COMMANDS:
            return None
        module, attr, _ = COMMANDS[name]
        if not _module_exists(module):
            return None
        return getattr(importlib.import_module(module), attr)

    def format_commands(self, ctx, formatter):
        rows = [(name, COMMANDS[name][2]) for name in self.list_commands(ctx)]
        if rows:
            with formatter.section("Commands"):
                formatter.write_dl(rows)


def _module_exists(module: str) -> bool:
    import importlib.util
    return importlib.util.find_spec(module) is not None


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="reach")
@click.option("--debug", is_flag=True, help="Show full tracebacks instead of one-line errors.")
@click.pass_context
def cli(ctx, debug):
    """reach: capture, label, model and evaluate human reach-and-place action.

    A session folder holds the takes of one recording session; a dataset folder what
    `build-dataset` made of sessions; a run folder what `train` made of a dataset.
    """
    if debug:
        os.environ["REACH_DEBUG"] = "1"


def not_utf8_argument(args) -> str | None:
    """The one-line complaint about the first command-line argument that is not valid UTF-8
    (Python hands such bytes on as lone surrogates), or None. reach writes paths and text into
    UTF-8 files (session.json, labels, manifests), so a session or dataset path, or a note, in
    another encoding would fail only after the work: it is refused before any."""
    for k, arg in enumerate(args):
        try:
            arg.encode("utf-8")
        except UnicodeEncodeError:
            shown = os.fsencode(arg).decode("utf-8", "backslashreplace")
            option = args[k - 1] if k and args[k - 1].startswith("-") else None
            what = f'{option} "{shown}"' if option else f'argument "{shown}"'
            return (f"{what} is not valid UTF-8; reach stores paths and text as UTF-8 "
                    "(rename the folder or retype the text in UTF-8)")
    return None


def main(argv=None):

    # OpenMP threads spin a long while before they sleep; whenever another process holds one
    # of the cores that makes torch several times slower (training step measured here: 0.34 s
    # idle, 2.6-5.7 s beside one busy process). A short spin keeps the idle speed (0.34 s) and
    # bounds the loss under load (0.86 s); sleeping at once (OMP_WAIT_POLICY=PASSIVE) cost
    # 1.6x when idle. Set before torch loads; a user's own setting wins.
    os.environ.setdefault("GOMP_SPINCOUNT", "20000")

    debug = "--debug" in (argv if argv is not None else sys.argv[1:])
    install_logging()
    complaint = not_utf8_argument(list(argv if argv is not None else sys.argv[1:]))
    if complaint:
        click.echo(f"Error: {complaint}", err=True)
        sys.exit(1)
    try:
        rv = cli.main(args=argv, prog_name="reach", standalone_mode=False)
    except click.exceptions.Exit as exc:
        sys.exit(exc.exit_code)
    except click.ClickException as exc:
        exc.show()
        sys.exit(exc.exit_code)
    except (click.exceptions.Abort, KeyboardInterrupt):
        click.echo("Aborted.", err=True)
        sys.exit(130)
    except ReachError as exc:
        if debug:
            raise
        click.echo(f"Error: {exc}", err=True)
        sys.exit(1)
    except BrokenPipeError:
        sys.exit(1)
    except Exception as exc:  # an unexpected failure still gets one line, not a traceback
        if debug:
            raise
        click.echo(f"Error: {type(exc).__name__}: {exc} (run with --debug for the traceback)", err=True)
        sys.exit(1)
    sys.exit(rv if isinstance(rv, int) else 0)


if __name__ == "__main__":
    main()
