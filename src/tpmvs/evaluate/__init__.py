"""tpmvs.evaluate (under construction)."""
