"""Engine benchmark: ``python bench/engine.py [--worlds 1,20,256] [--device cpu]`` (same as ``warpgait bench engine``)."""

import sys

from warpgait.bench import main

if __name__ == "__main__":
    sys.exit(main(["engine", *sys.argv[1:]]))
