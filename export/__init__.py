"""contrack.export"""
