"""``key()``: the metadata of one configuration key (doc string, unit, bounds).

Config tables are dataclasses whose fields are ``Annotated[type, key(...)]``; msgspec
reads the type and bounds when it validates a table, and ``twinrotor.config_tables``
derives the JSON Schema and the key table of docs/configuration.md from the same annotations.
"""

from __future__ import annotations

from msgspec import Meta


def key(doc: str, unit: str | None = None, **bounds: float) -> Meta:
    """The metadata of one key: its doc string, unit and msgspec bounds (ge, gt, le, lt)."""
    return Meta(description=doc, extra_json_schema={"unit": unit} if unit else None, **bounds)
