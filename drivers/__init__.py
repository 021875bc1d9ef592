"""The host end of a link: the drivers that adapt a block's UART or CANopen link to the core's
sample and parameter interfaces (``sinsbench.link.BlockLink``). The folder sits at the top of the
source tree and ships inside the package as ``sinsbench.drivers`` (docs/architecture.md)."""
