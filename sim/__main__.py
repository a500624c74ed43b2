"""``python -m sim crazyflie|mavlink ...``: simulated vehicles speaking real wire protocols."""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

_KINDS = {
    "crazyflie": "sim.crazyflie",
    "mavlink": "sim.mavlink",
}


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0] not in _KINDS:
        print(f"usage: python -m sim {{{','.join(_KINDS)}}} [--help]", file=sys.stderr)
        return 2
    logging.basicConfig(
        level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s"
    )
    module = importlib.import_module(_KINDS[argv[0]])
    parser = argparse.ArgumentParser(prog=f"python -m sim {argv[0]}")
    module.add_arguments(parser)
    args = parser.parse_args(argv[1:])
    code: int = module.run(args)
    return code


if __name__ == "__main__":
    raise SystemExit(main())
