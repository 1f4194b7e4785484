"""Research tools: the ESA tuner, fault campaigns, the paper's reproduction, calibration."""
