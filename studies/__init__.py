"""Scripts that measure: DCM speed, the clairvoyant probe, the scene gallery, report screenshots, same results."""
