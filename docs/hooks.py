"""MkDocs hook: parts of pages generated from the code, so that they cannot drift from it.

``<!-- scene-keys -->`` becomes the table of every scene key (fem_couette.model.scene.key_table: the fields'
defaults, units, meanings and checks); ``<!-- exit-codes -->`` the command line's exit codes (cli.EXIT_CODES);
``<!-- units -->`` the units of the quantities of interest (analysis.quantities).
"""

from fem_couette import cli
from fem_couette.analysis.quantities import units_table
from fem_couette.model.scene import key_table


def exit_codes() -> str:
    return "\n".join(["| code | meaning |", "|---|---|", *(f"| {c} | {m} |" for c, m in cli.EXIT_CODES.items())])


def on_page_markdown(markdown, page, config, files):
    return (markdown.replace("<!-- scene-keys -->", key_table()).replace("<!-- exit-codes -->", exit_codes())
            .replace("<!-- units -->", units_table()))
