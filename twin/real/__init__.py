"""Real mode: drivers for the HIWIN controller (HRSS over TCP), the XEG-32 gripper and the cameras,
plus the controller emulator (twin.real.emulator) that real mode is tested against on loopback."""
