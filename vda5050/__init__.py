"""VDA 5050: orders and factsheets exported from plans, and the MQTT link to vehicles.

paho-mqtt is imported inside the functions that talk to a broker, so that
exporting an order needs no MQTT client.
"""
