"""``agridem demo``: one quick virtual ring shear test, the smallest look at the package.

The quick ring shear on flax residue at the paper's three normal stresses, with the
paper's microparameters (Table 6), ending with the friction angle against the measured
one (Table 1), in about two minutes. ``make demo`` runs the main job instead, the whole
study: ``agridem paper --quick`` (:mod:`agridem.cli.paper`).
"""
from __future__ import annotations

from pathlib import Path

import typer


def demo(out: Path = typer.Option(Path("out/demo"), "--out", help="Output directory."),
         material: str = typer.Option("flax", "--material", help="Crop residue of the paper."),
         progress: bool = typer.Option(True, "--progress/--no-progress",
                                       help="Show progress bars.")) -> None:
    """Run the quick ring shear test on a residue of the paper (the default small case)."""
    from agridem.cli import app

    # Through the command line of ``rst``, so that every option it has keeps its default.
    args = ["rst", "--material", material, "--quick", "--pressures", "12.5e3,25e3,50e3",
            "--seed", "1", "--out", str(out)]
    if not progress:
        args.append("--no-progress")
    app(args, standalone_mode=False)
