"""The controller emulator behind `twin emulate`: an HRSS protocol server on loopback in front of an
emulated controller (modes, servo, override, motion queue, alarms) and its own MuJoCo cell (arm,
XEG-32, objects, camera), with fault injection and a log of every command received."""

from twin.real.emulator.cell import CellDifferences
from twin.real.emulator.faults import Fault
from twin.real.emulator.server import Emulator, EmulatorSettings

__all__ = ["CellDifferences", "Emulator", "EmulatorSettings", "Fault"]
