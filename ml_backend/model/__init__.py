"""The face model's shared pieces: eq. 1 / eq. 2 (numpy and torch), UV maps, the camera, ARKit names, parsing regions."""
