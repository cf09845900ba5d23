"""Regenerate what is derived from the config declarations (``twinrotor.config_tables``):
the key table of the Configuration page, ``docs/configuration.md`` (between its
``config-keys`` markers), and the JSON Schema
``docs/twinrotor-config.schema.json``. ``tests/test_config_schema.py`` fails when either
is out of date.

    python tools/config_docs.py          # rewrite both
    python tools/config_docs.py --check  # exit 1 if either is out of date
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from twinrotor.config_tables import json_schema_text, markdown_reference

ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "docs" / "configuration.md"
SCHEMA = ROOT / "docs" / "twinrotor-config.schema.json"
START, END = "<!-- config-keys:start -->\n", "<!-- config-keys:end -->\n"


def page_with_table(text: str) -> str:
    """``text`` with the generated key table between the markers."""
    head, rest = text.split(START, 1)
    _, tail = rest.split(END, 1)
    return head + START + markdown_reference() + END + tail


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--check", action="store_true", help="only check, write nothing")
    args = parser.parse_args(argv)
    wanted = {PAGE: page_with_table(PAGE.read_text()), SCHEMA: json_schema_text()}
    stale = [p for p, text in wanted.items() if not p.exists() or p.read_text() != text]
    if args.check:
        for path in stale:
            print(f"{path.relative_to(ROOT)} is out of date: run python tools/config_docs.py")
        return 1 if stale else 0
    for path in stale:
        path.write_text(wanted[path])
        print(f"wrote {path.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
