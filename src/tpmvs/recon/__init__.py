"""tpmvs.recon (under construction)."""
