"""DriveGuard: restoring attacked camera frames with spatio-temporal autoencoders."""
