"""The floor below every stage: errors, checks, files, locks, outputs, geometry, the skeleton,
the sensor records, the colour camera model, the marked box and the body frame. Imports no stage."""
