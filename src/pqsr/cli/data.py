"""The public data sets behind pqsr's figures: ``pqsr data`` (what they are, where from, on
what terms, in what layout), ``pqsr data check DIR`` and ``pqsr data get NAME --to DIR``."""

import functools
from pathlib import Path
from typing import Annotated

import typer

from .common import EXPERIMENTS, app, progress_bar, say, user_errors

data_app = typer.Typer(
    no_args_is_help=False,
    help="The public data sets pqsr's figures were measured on; check a folder; fetch them.",
)
app.add_typer(data_app, name="data", rich_help_panel=EXPERIMENTS)


@data_app.callback(invoke_without_command=True)
@user_errors
def data(context: typer.Context) -> None:
    """List the public data sets pqsr's figures were measured on: what, whom to cite, where
    their authors publish them, their terms, and the layout pqsr expects."""
    if context.invoked_subcommand is not None:
        return
    from ..io.datasets import data_sets

    for data_set in data_sets().values():
        say(f"{data_set.name}: {data_set.title}")
        say(f"  cite:      {data_set.citation}")
        say(f"  published: {data_set.published}")
        say(f"  terms:     {data_set.terms}")
        if data_set.source:
            megabytes = data_set.size / 1e6
            say(f"  get:       pqsr data get {data_set.name} --to DIR ({megabytes:.1f} MB)")
        else:
            say(f"  get:       by hand: {data_set.get_by_hand}")
        shown = ", ".join(f.path for f in data_set.files[:3])
        more = f" and {len(data_set.files) - 3} more" if len(data_set.files) > 3 else ""
        say(f"  layout:    DIR/{data_set.name}/ holding {shown}{more}")
    say("pqsr data check DIR says which of them a folder holds, and what then runs.")


@data_app.command("check")
@user_errors
def check(
    folder: Annotated[Path, typer.Argument(help="A data folder, laid out as `pqsr data` lists.")],
) -> None:
    """Which data sets a folder holds (every file by SHA-256), and which commands then run."""
    from ..io.datasets import check_folder

    checks = check_folder(folder)
    complete = {c.data_set.name for c in checks if c.complete}
    for found in checks:
        name, n = found.data_set.name, len(found.data_set.files)
        if found.complete:
            say(f"{name}: complete, {n} files as recorded")
        elif not found.present and not found.changed:
            say(f"{name}: absent (pqsr data lists where it comes from)")
        else:
            say(f"{name}: {len(found.present)} of {n} files as recorded")
            for path in found.changed[:5]:
                say(f"  changed (another SHA-256): {path}")
            for path in found.missing[:5]:
                say(f"  missing: {path}")
            hidden = len(found.changed[5:]) + len(found.missing[5:])
            if hidden:
                say(f"  and {hidden} more")
    runnable = [
        command.format(dir=folder)
        for found in checks
        if found.complete and set(found.data_set.needs) <= complete
        for command in found.data_set.commands
    ]
    if runnable:
        say("These commands will run:")
        for command in runnable:
            say(f"  {command}")


@data_app.command("get")
@user_errors
def get(
    name: Annotated[list[str], typer.Argument(help="Data sets, as `pqsr data` names them.")],
    to: Annotated[Path, typer.Option("--to", help="The data folder to fetch into.")],
    source: Annotated[
        str | None,
        typer.Option(help="A mirror's base URL (https://, http:// or file://) instead."),
    ] = None,
) -> None:
    """Fetch data sets from where their authors publish them (resumable, checksums
    verified); nothing else ever downloads."""
    from ..io.datasets import data_set
    from ..io.download import fetch

    chosen = [data_set(each) for each in name]  # every name checked before any fetch
    for found in chosen:
        with progress_bar() as bar:
            task = bar.add_task(f"fetching {found.name}", total=found.size)
            files = fetch(found, to, source, functools.partial(bar.advance, task))
        say(f"{found.name}: {len(files)} files in {to / found.name}, checksums as recorded")
