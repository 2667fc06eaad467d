"""Firmware model of the drive's controller board: numpy (+ optional numba), no I/O, no CAN.

It receives what a drive measures (ADC codes of two phase currents, an encoder
count) and answers with a gate vector (FCS-MPC) or three PWM duty codes (FOC).

Modules (one concept each):

==================  ==============================================================
``signals``         plant <-> firmware boundary types (Measurement, commands, log)
``config``          firmware configuration dataclasses
``firmware``        :func:`~firmware_model.firmware.build_firmware`, the MPC firmware
``workspace``       flat state layout the step kernels work on (shared MPC/FOC header)
``foc``             cascade FOC firmware (P / PI / PI, decoupling, back-EMF FF)
``svpwm``           centre-aligned SVPWM, 12-bit duty codes
``transforms``      amplitude-invariant Clarke/Park, switching states
``ramp``            ramp generator (exact square-wave acceleration profile)
``predictor``       Taylor discrete model of eq. (10), mid-step Park angle
``ekf``             scalar extended Kalman filter over [i_d, i_q, omega, theta, T_l]
``mpc``             FCS-MPC candidate evaluation, cost (17)-(21)
``weights``         Table II readings and pole-placement design of the weights
``sensors``         ADC / encoder decoding
``reference``       straightforward numpy EKF + MPC (benchmark baseline, cross-check)
``clock``           the only clock use: optional busy-wait per step
``jit``             :func:`~firmware_model.jit.kernel`: numba when present, else plain
==================  ==============================================================

The hot path (each firmware step as one kernel, :func:`~firmware_model.firmware.mpc_step`
and :func:`~firmware_model.foc.foc_step`, over the ``ekf``, ``mpc``, ``predictor``,
``ramp``, ``svpwm`` kernels) is plain Python over floats, tuples and flat buffers,
compiled by numba when it is installed (``pip install -e '.[fast]'``) and run as is
otherwise (``HIL_JIT=0``); both give the same bits.
"""
