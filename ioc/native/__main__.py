"""``python -m ioc.native build``: compile the solver kernels for the installed Pinocchio now."""

from __future__ import annotations

import argparse
import sys
import time

from ioc.native.build import BuildError, build_module, cache_dir


def main(argv: list[str] | None = None) -> int:
    """Builds the module (or says where it is); exit 1 with one line if the build fails."""
    parser = argparse.ArgumentParser(prog="python -m ioc.native", description=__doc__)
    parser.add_argument("action", choices=["build", "where"])
    args = parser.parse_args(argv)
    if args.action == "where":
        print(cache_dir())
        return 0
    start = time.monotonic()
    try:
        path = build_module()
    except BuildError as error:
        print(f"ioc: native kernels not built: {error}", file=sys.stderr)
        return 1
    print(f"ioc: native kernels built in {time.monotonic() - start:.0f} s: {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
