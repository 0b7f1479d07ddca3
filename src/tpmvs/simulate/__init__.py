"""tpmvs.simulate (under construction)."""
