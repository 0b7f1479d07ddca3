"""tpmvs.capture (under construction)."""
