"""The plant emulator: wheel, vehicle, tyre, brake and sensors as a pure step, and its node."""
