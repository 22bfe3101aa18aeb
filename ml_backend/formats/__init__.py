"""File formats: the persona, the motion, Live Link Face CSV, the npz helpers (each versioned, validated on load)."""
