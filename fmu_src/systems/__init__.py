"""The closed loop as a system other tools load in one go: its wiring (``loop``), the SSP package (``ssp``), the
Open Simulation Platform system structure (``osp``), the container FMU (``container``) and the fmi-cross-check
artifacts (``crosscheck``)."""
