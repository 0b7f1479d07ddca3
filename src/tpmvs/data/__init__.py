"""tpmvs.data (under construction)."""
