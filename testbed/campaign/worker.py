"""``python -m testbed.campaign.worker SPEC.json OUT_DIR [BUILTIN.json]``: run one spec in a fresh interpreter.

Used where forking is not possible (inside Dask worker processes): the run
gets a process of its own all the same, so a crash or a hang stays in it.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def main(argv: list[str]) -> int:
    """Run one campaign run in this process (the entry point of a spawned worker).

    Parameters
    ----------
    argv : list of str
        ``[spec.json, run_folder]`` or ``[spec.json, run_folder, builtin.json]``: the run's resolved spec, the
        folder its files are written to, and optionally the map of builtin FMUs (key as a JSON list) to their
        built paths.

    Returns
    -------
    int
        0 (a failed run is written to its folder as an error status, not returned).
    """
    from testbed.campaign.execute import execute_run
    from testbed.campaign.spec import RunSpec

    spec = RunSpec.from_json(json.loads(Path(argv[0]).read_text()))
    builtin = {}
    if len(argv) > 2:
        builtin = {tuple(json.loads(k)): v for k, v in json.loads(Path(argv[2]).read_text()).items()}
    execute_run(spec, Path(argv[1]), builtin)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
