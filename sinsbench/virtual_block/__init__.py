"""The virtual SINS-R1 block: the ICD's behaviour (:mod:`.block`) served over UART
(:mod:`.uart_server`) and CANopen (:mod:`.can_server`), with samples from the simulated physics."""
