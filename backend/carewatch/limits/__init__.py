"""Rate limits of costly requests (a PDF report, a test delivery), per user and per patient, shared by every API process."""
