"""One way to read a YAML file given by a user: a one-line error naming the file, never a traceback.

The launcher's config, the fleet problem, the recorder's storage config and QoS overrides all
come from files a user writes; each caller raises its own error type (ConfigError, BagError,
ValueError) so that its command exits 2 with the line.  ROS-free.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import yaml


def read_yaml(path: str | os.PathLike[str], what: str, error: type[Exception] = ValueError) -> Any:
    """The YAML document in ``path`` (None for an empty file).

    Raises:
        error: one line naming ``what`` and the path when the file cannot be read or is not YAML.
    """
    try:
        text = Path(path).read_text()
    except OSError as exc:
        raise error(f"cannot read {what} '{path}': {exc.strerror}") from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise error(f"{what} '{path}': invalid YAML: {str(exc).splitlines()[0]}") from None
