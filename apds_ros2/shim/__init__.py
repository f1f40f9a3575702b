"""The course's ros_shim HTTP protocol, served: the endpoint, the web page and `./apds sim`."""
