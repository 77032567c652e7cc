"""The three nodes: device, robot, assist.  Each talks to a Bus and a Clock, never to zenoh."""
