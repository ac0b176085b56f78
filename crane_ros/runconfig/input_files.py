"""Reading the files a user hands crane-sil (scenarios, parameter files, sweep specs) within a
size limit, so that a huge file is refused before it is parsed (no rclpy).

A scenario is parsed, checked, written into ``run_info.yaml`` and embedded in the bag; a 50 MB
file took 87 s to load and was copied twice. No real input comes near :data:`MAX_INPUT_BYTES`
(the shipped scenarios and parameter files are a few kB).
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ['MAX_INPUT_BYTES', 'InputTooLarge', 'read_input_text']

#: The largest scenario, parameter file or sweep spec read [bytes] (1 MB).
MAX_INPUT_BYTES = 1_000_000


class InputTooLarge(ValueError):
    """An input file is larger than :data:`MAX_INPUT_BYTES`."""


def _too_large(size: int | str) -> InputTooLarge:
    return InputTooLarge(f'the file has {size} bytes, more than the limit of '
                         f'{MAX_INPUT_BYTES} bytes (1 MB) for an input file')


def read_input_text(path: str | Path, limit: int = MAX_INPUT_BYTES) -> str:
    """The text of ``path`` (UTF-8), refused before parsing if it exceeds ``limit`` bytes.

    The size is checked on the open file (``fstat``), and at most ``limit + 1`` bytes are
    read, so a pipe or a file that grows while it is read is refused too.

    Raises
    ------
    InputTooLarge
        Above ``limit`` bytes.
    OSError, UnicodeDecodeError
        As ``Path.read_text`` would.
    """
    with open(path, 'rb') as fh:
        size = os.fstat(fh.fileno()).st_size
        if size > limit:
            raise _too_large(size)
        data = fh.read(limit + 1)
    if len(data) > limit:
        raise _too_large(f'more than {limit}')
    return data.decode('utf-8')
