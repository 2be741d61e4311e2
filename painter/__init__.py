"""The painter half of DroneLight: glove -> gesture -> letter -> glyph strokes -> flight plan -> drone."""
