"""The controller's RTDE registers and the inputs clients may write.

Registers are plain storage; what they mean is decided by the program that runs
(here, `control_script`), exactly as on the real controller.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

__all__ = ["BIT_REGISTERS", "COUNT", "Registers", "bit", "with_bit"]

#: int and double registers 0..47 in each direction.
COUNT = 48
#: Bit registers addressable one by one over RTDE (0..63 only as 32-bit words).
BIT_REGISTERS = range(64, 128)


def _zeros() -> list[float]:
    return [0.0] * COUNT


def _izeros() -> list[int]:
    return [0] * COUNT


@dataclass
class Registers:
    """Input and output registers, bit registers as one 128-bit integer per direction."""

    input_int: list[int] = field(default_factory=_izeros)
    input_double: list[float] = field(default_factory=_zeros)
    input_bits: int = 0
    output_int: list[int] = field(default_factory=_izeros)
    output_double: list[float] = field(default_factory=_zeros)
    output_bits: int = 0
    speed_slider_mask: int = 0
    speed_slider_fraction: float = 1.0
    standard_digital_output_mask: int = 0
    standard_digital_output: int = 0
    external_force_torque: tuple[float, ...] = (0.0,) * 6

    def copy(self) -> Registers:
        """A snapshot that later writes do not change."""
        return replace(
            self,
            input_int=list(self.input_int),
            input_double=list(self.input_double),
            output_int=list(self.output_int),
            output_double=list(self.output_double),
        )


def bit(word: int, index: int) -> bool:
    return bool(word >> index & 1)


def with_bit(word: int, index: int, value: bool) -> int:
    return word | 1 << index if value else word & ~(1 << index)
