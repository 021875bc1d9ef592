"""The simulator: the physics of a block on its pad (:mod:`.physics`), scenario files
(:mod:`.scenarios`), the virtual SINS-R1 block's ICD behaviour (:mod:`.block`) and its servers on a UART
(:mod:`.uart_server`) and on CANopen (:mod:`.can_server`)."""
