"""What the JSON-writing benchmark scripts share: log the result, and write it where asked."""
from __future__ import annotations

import json
import logging
from pathlib import Path

LOGGER = logging.getLogger(__name__)


def report(result: dict, output: Path | None) -> dict:
    """Logs ``result`` as indented JSON and writes it to ``output`` (when given); returns it."""
    text = json.dumps(result, indent=1)
    LOGGER.info("%s", text)
    if output is not None:
        Path(output).write_text(text + "\n")
    return result
