"""measure: an image against its reference: error metrics, the noise floor, and the one tone map they score in."""
