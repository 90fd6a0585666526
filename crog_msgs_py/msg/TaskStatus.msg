# Progress of one instruction. Every instruction ends in SUCCEEDED or FAILED.
uint8 RECEIVED=0
uint8 PERCEIVED=1
uint8 PLANNING=2
uint8 EXECUTING=3
uint8 SUCCEEDED=4
uint8 FAILED=5

builtin_interfaces/Time stamp
string request_id
string instruction
uint8 phase
string node        # which node reports (perception, grasp_executor)
string arm         # left, right, or empty before an arm is chosen
string reason      # human-readable detail; set on FAILED
