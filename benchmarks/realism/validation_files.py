"""Write the file names of the long-horizon validation sets (the rule of ``long_horizon_common``, applied to the data).

The pretrained drivers' cards name their held-out recordings by file from this record:

    python benchmarks/realism/validation_files.py --out benchmarks/results/long_horizon_v4/validation_files.json
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent))

import long_horizon_common as common  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    _, i80_val = common.load_pairs()
    _, us101_val = common.load_us101()
    record = {
        "command": "python benchmarks/realism/validation_files.py --out " + str(args.out),
        "i80_20s": {
            "folder": common.I80.name,
            "rule": f"the last {common.N_VAL_PAIRS} pairs by start time",
            "files": [Path(s.source).name for s in i80_val],
        },
        "us101_5s_all": {
            "folder": common.US101.name,
            "rule": "every 4th scene by sorted file name",
            "files": [Path(s.source).name for s in us101_val],
        },
    }
    args.out.write_text(json.dumps(record, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
