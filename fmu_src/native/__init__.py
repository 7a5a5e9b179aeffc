"""Native (C) FMUs of issue 7: the C sources of the law, the MPC, the plant, the reference and the FMI 2.0 layer,
with the Python generators that write their design headers at build time."""
