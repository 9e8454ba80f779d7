"""Robot descriptions shipped with paintopt as the package ``paintopt.robots`` (this folder):
find their files with :func:`paintopt.resources.robot_file`, which works in a checkout and in an
installed wheel alike."""
