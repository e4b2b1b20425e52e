"""Local sensitivities of the occupant peaks to the bag parameters, designs 1-3,
tests 1-2, gas and spring bags (IDAS forward sensitivities).

    python studies/sensitivity_local.py
"""
from crashdae.app.study.sensitivity import format_local, local_table

if __name__ == "__main__":
    print(format_local(local_table()))
