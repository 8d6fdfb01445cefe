"""Replace a generated table in a Markdown document, in place, between its markers.

A generated block in docs/ looks like this (blank lines inside so Markdown sees a table):

    <!-- table:NAME written by CMD; do not edit by hand -->

    | ... |

    <!-- /table:NAME -->

``write(path, name, cmd, body)`` replaces what is between the two markers with ``body`` and
rewrites the opening marker with ``cmd``; the rest of the file is left byte for byte. The markers
must already be in the file (put there once by hand): a missing or doubled marker is an error,
never a table appended somewhere. Used by tests/e2e/tables.py and tests/matrix/summary.py; the
compare_controllers example (examples/compare_controllers.rs) writes the same markers itself.
"""

from __future__ import annotations

import re
from pathlib import Path


def _open(name: str) -> re.Pattern:
    return re.compile(r"^<!-- table:" + re.escape(name) + r" .*?-->\n", re.M)


def replace(text: str, name: str, cmd: str, body: str) -> str:
    """text with the block NAME's content replaced by body (ValueError if the markers are not
    there exactly once each, in order)."""
    starts = list(_open(name).finditer(text))
    end = f"<!-- /table:{name} -->"
    if len(starts) != 1 or text.count(end) != 1:
        raise ValueError(f"table {name}: expected one '<!-- table:{name} ...-->' and one '{end}', "
                         f"found {len(starts)} and {text.count(end)}")
    s, e = starts[0], text.index(end)
    if e < s.end():
        raise ValueError(f"table {name}: the closing marker comes before the opening one")
    head = f"<!-- table:{name} written by {cmd}; do not edit by hand -->\n"
    return text[:s.start()] + head + "\n" + body.strip("\n") + "\n\n" + text[e:]


def write(path: Path, name: str, cmd: str, body: str) -> bool:
    """Replace the block NAME in the file at path; True if the file changed."""
    path = Path(path)
    old = path.read_text()
    new = replace(old, name, cmd, body)
    if new != old:
        path.write_text(new)
    return new != old


def run(who: str, path: Path | None, name: str, cmd: str, render) -> int:
    """A writer's command line: render() the table, then print it, or write it into the block
    NAME of the file at path. Returns the exit status: 1 (and the reason on stderr, the file
    left as it was) when render or write fails with OSError, ValueError or KeyError."""
    import sys

    try:
        md = render()
        if path is None:
            print(md)
        else:
            changed = write(path, name, cmd, md)
            print(f"{path}: table {name} {'rewritten' if changed else 'unchanged'}", file=sys.stderr)
    except (OSError, ValueError, KeyError) as e:
        print(f"{who}: {e}", file=sys.stderr)
        return 1
    return 0
