"""The `popout` command line: the deformation benchmark, point-cloud and image deformation,
reconstruction.

Subcommands are imported lazily: COMMANDS names the module and function that add each one's
parser, and only the chosen command's module is imported (torch, the solvers and the
reconstructor cost seconds); the others appear as their one-line help, which is all that
`popout --help` shows.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence
from dataclasses import dataclass

from pipelines.errors import CommandError


@dataclass(frozen=True)
class Subcommand:
    """Where a subcommand's parser is added (`register(commands)` of `module`, which may add
    others of its module too) and its line in `popout --help`."""

    module: str
    register: str
    help: str


COMMANDS = {
    "evaluate": Subcommand("pipelines.commands.evaluate", "add_evaluate",
                           "the paper's deformation benchmark on a shard folder's test split"),
    "calibrate": Subcommand("pipelines.commands.evaluate", "add_calibrate",
                            "choose the inference settings of a checkpoint on the validation "
                            "split"),
    "ablation": Subcommand("pipelines.commands.evaluate", "add_ablation",
                           "the paper's Table 4: several trained variants under one protocol"),
    "deform": Subcommand("pipelines.commands.deform", "add_deform",
                         "deform a point cloud with learned bounded biharmonic weights"),
    "reconstruct": Subcommand("pipelines.reconstruction.cli", "add_reconstruct",
                              "reconstruct the object of an image as a coloured point cloud"),
    "recon-eval": Subcommand("pipelines.reconstruction.cli", "add_recon_eval",
                             "reconstruction quality on held-out renders"),
    "deform-image": Subcommand("pipelines.image.cli", "add_deform_image",
                               "deform the object in an image as if it were 3D"),
    "image-benchmark": Subcommand("pipelines.image.cli", "add_image_benchmark",
                                  "the paper's Table 3 and the image check on held-out renders"),
    "edit": Subcommand("pipelines.image.edit.cli", "add_edit",
                       "a local web page to deform an image interactively"),
}


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The `popout` parser: `command`'s subparser in full (its module imported), every other
    subcommand as its name and help."""
    parser = argparse.ArgumentParser(
        prog="popout",
        description="Pop-Out Motion: learned shape Laplacians for 3D-aware deformation.")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, sub in COMMANDS.items():
        if name in commands.choices:
            continue  # added by an earlier command's register
        if name == command:
            getattr(importlib.import_module(sub.module), sub.register)(commands)
        else:
            commands.add_parser(name, help=sub.help)
    return parser


def chosen_command(argv: Sequence[str]) -> str | None:
    """The subcommand an argument list names (the first argument that is not an option)."""
    return next((arg for arg in argv if not arg.startswith("-")), None)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the `popout` console script."""
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser(chosen_command(argv)).parse_args(argv)
    try:
        return args.func(args)
    except (FileNotFoundError, ValueError, CommandError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
