"""contrack.contacts"""
