"""The reader half of DroneLight: camera -> frames -> long exposure -> CNN -> distress alarm."""
