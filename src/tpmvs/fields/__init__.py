"""tpmvs.fields (under construction)."""
