"""Write the world tree into checkpoints saved before croprl saved worlds whole.

    python scripts/upgrade_checkpoint.py report/policy.pt [more.pt ...]

Such a checkpoint names a built-in world and its field's f and A only; croprl loads it with a warning
naming the values it assumes (this version's built-in world). This writes that world into the
checkpoint, atomically, so that it loads without the warning: run it only on checkpoints trained with
the values the warning names.
"""

from __future__ import annotations

import sys

from croprl.policy.checkpoint import load_checkpoint, save_checkpoint
from croprl.policy.run_config import upgrade_config


def main(paths: list[str]) -> int:
    if not paths:
        print(__doc__, file=sys.stderr)
        return 2
    for path in paths:
        payload = load_checkpoint(path)
        if isinstance(payload.get("config", {}).get("world"), dict):
            print(f"{path}: already holds its world tree")
            continue
        payload["config"] = upgrade_config(payload["config"], path)
        payload.pop("format", None)
        save_checkpoint(payload, path)
        print(f"{path}: world tree written ({payload['config']['world']['name']})")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
