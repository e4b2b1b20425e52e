"""Adaptive (IDAS, IDA) vs fixed-step (1e-4/1e-5/1e-6 s) on the same models.

    python studies/steps_study.py OUT_DIR [--quick]

Same as `crashdae study steps --out OUT_DIR [--quick]`.
"""
import sys

from crashdae.app.study import steps

if __name__ == "__main__":
    print(steps.run(sys.argv[1] if len(sys.argv) > 1 else "out/steps", quick="--quick" in sys.argv))
