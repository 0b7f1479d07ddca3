"""tpmvs.physics (under construction)."""
