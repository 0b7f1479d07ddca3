"""tpmvs.render (under construction)."""
