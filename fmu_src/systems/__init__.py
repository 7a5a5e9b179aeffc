"""The closed loop as a system other tools load in one go, wired by ``fmu_src.interface.CONNECTIONS``: the SSP
package (``ssp``), the Open Simulation Platform system structure (``osp``) and the container FMU (``container``),
written together by ``write``."""
