"""Firmware model of the drive's controller board: pure numpy, no I/O, no CAN.

It receives what a drive measures (ADC codes of two phase currents, an encoder
count) and answers with a gate vector (FCS-MPC) or three PWM duty codes (FOC).
"""
