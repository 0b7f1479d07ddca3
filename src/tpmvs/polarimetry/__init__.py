"""tpmvs.polarimetry (under construction)."""
