"""contrack.core"""
