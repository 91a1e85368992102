"""Fleet-wide assets: the recalibration schedule over every machine's model history."""
