"""The controller of the paper (ISMC + interval predictor + LMI state feedback + MPC) and the FMU sources."""
