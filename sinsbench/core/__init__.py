"""The core: pure models and math (Earth, attitude, the error model and coefficient set, alignment,
navigation, fits, observability, stillness, the countdown's shape). Arrays in, numbers out; nothing here
opens a file, a port or a thread, and nothing here imports the session, the simulator or a driver."""
