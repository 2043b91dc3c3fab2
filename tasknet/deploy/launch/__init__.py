"""The launcher and its supervision: the processes of a run, their argv, faults applied, the verdict."""
