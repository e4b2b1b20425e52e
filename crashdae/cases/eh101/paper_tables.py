"""The paper's crash results that the EH101 case is compared with and calibrated on."""

#: paper Tables 6 and 7: peak vertical accelerations (g, the paper's sign) of pilot,
#: passenger and engine, by test and airbag design (rigid seats, gear up)
PAPER = {
    1: {"none": (-71, -140, -56), "design1": (-36, -40, -37), "design2": (-21, -30, -28),
        "design3": (-33, -40, -37)},
    2: {"none": (-160, -225, -58), "design1": (-80, -77, -49), "design2": (-60, -55, -39),
        "design3": (-75, -70, -47)},
}
