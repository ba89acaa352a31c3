"""tetherlift's orchestration: compose config -> expand runs -> execute -> write -> report."""
