"""Check this problem's parts: `python check.py ii` (one part) or `python check.py` (all).
The same as `python check.py 3.ii` in the kit's folder; see that file for the options."""
import runpy
import sys
from pathlib import Path

if __name__ == "__main__":
    main = runpy.run_path(str(Path(__file__).resolve().parents[1] / "check.py"))["main"]
    sys.exit(main(problem=3))
