"""Dynamic parameter identification of the arm (paper §4.1, Eq. 29-40)."""
