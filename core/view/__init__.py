"""Seeing the cell: its picture in rerun, live from the bus (``live``), replayed from a run record
(``replay``), both drawn by one module (``scene``) and sent where ``sink`` says."""
