"""tpmvs.baselines (under construction)."""
