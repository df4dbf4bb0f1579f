"""HTTP API, job queue, SDK and CLI of assembly-modes (DESIGN.md section 4)."""
