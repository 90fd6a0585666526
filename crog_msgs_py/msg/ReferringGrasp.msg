# The answer of the perception node to one instruction.
std_msgs/Header header     # header of the colour frame the prediction was made on
string request_id
string instruction
Grasp[] grasps             # ranked, best first, in original image pixels
float64 grounding_score    # confidence that the mask is the referred object, in [0, 1]
uint32 mask_area           # pixels in the predicted mask
