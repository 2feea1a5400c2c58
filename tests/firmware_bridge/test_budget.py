"""The link budget at our default rates fits half of a 57600 baud UART, and the committed
LINK_BUDGET.md is what the code computes (regenerate: see firmware_bridge/sitl/budget.py)."""

from __future__ import annotations

from pathlib import Path

from seadrone.firmware_bridge.sitl import budget

BUDGET_MD = Path(budget.__file__).with_name("LINK_BUDGET.md")


def test_default_rates_fit_half_of_57600_baud_in_each_direction():
    lines = budget.link_budget()
    capacity = budget.uart_bytes_s(57600)
    assert capacity == 5760.0
    for direction in (budget.DOWN, budget.UP):
        assert budget.direction_total_bytes_s(lines, direction) <= 0.5 * capacity
    # Even a half-duplex radio carrying both directions stays within half.
    both = sum(budget.direction_total_bytes_s(lines, d) for d in (budget.DOWN, budget.UP))
    assert both <= 0.5 * capacity


def test_frame_sizes_come_from_the_real_codec():
    by_name = {line.message: line for line in budget.link_budget(signed=False)}
    # MAVLink 2 header 10 + CRC 2 + payload; GLOBAL_POSITION_INT has a 28-byte payload.
    assert by_name["GLOBAL_POSITION_INT"].worst_bytes == 40
    for line in by_name.values():
        assert 12 < line.typical_bytes <= line.worst_bytes


def test_link_budget_markdown_is_current():
    assert BUDGET_MD.read_text() == budget.budget_markdown(budget.link_budget())
