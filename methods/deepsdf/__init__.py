"""methods/deepsdf"""
