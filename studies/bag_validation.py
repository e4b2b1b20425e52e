"""Reproduce the paper's bag validation (Figs 4-5), Tables 2-4 and Fig 10.

    python studies/bag_validation.py [OUT_DIR]      (default out/bag)

Same as `crashdae study bag --out OUT_DIR`.
"""
import sys

from crashdae.app.study import bag_validation

if __name__ == "__main__":
    print(bag_validation.run(sys.argv[1] if len(sys.argv) > 1 else "out/bag"))
