"""Links to hardware (UART, CANopen) that adapt a block to the core's sample interface.

The drivers themselves arrive with the drivers issue; the package exists so the layout and the
wheel are settled from the start.
"""
