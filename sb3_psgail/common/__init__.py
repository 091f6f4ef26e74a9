"""Code shared by the sb3-psgail algorithms, grouped by feature (as in sb3-contrib's ``common/``)."""
