"""Operations: systemd notification and watchdog, journald-friendly logs, the fleet's
Zenoh router, the shipped config files."""
