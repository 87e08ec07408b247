"""ROS message definitions of the project (package data: ``SeamFrame.msg``)."""
