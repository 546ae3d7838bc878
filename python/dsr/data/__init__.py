"""HOI trajectory data: schema, validated storage, importers, demonstrations, augmentation, calibration."""
