# SPDX-License-Identifier: Apache-2.0
"""The type hashes of the drive stack's interfaces as upstream's Jazzy packages generate them.

test_interfaces.py checks the ones built here against them; a node test checks what a
subscription advertises.
"""

UPSTREAM_HASHES = {
    "ackermann_msgs/msg/AckermannDrive":
        "RIHS01_acf287a224a947dd1b0b87d6d76cdb73f497b0237b8fc73be2173b2ebbb82c99",
    "ackermann_msgs/msg/AckermannDriveStamped":
        "RIHS01_48ca7612a08d3bb72744fd98b71b7cf2ea24c6ad50fa4e1aa0bbad963c90d8cf",
    "tf2_msgs/msg/TFMessage":
        "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087",
    "nav2_msgs/action/FollowPath":
        "RIHS01_9d95513552fb578cfb933d7e0160273911269cbdf4b348f1acb87d8a903b13cf",
    "nav2_msgs/action/FollowPath_Goal":
        "RIHS01_7ec8732a3a001bf92b87db3989ef6984b1a4b9b9e62e166543ffa72344ecd194",
    "nav2_msgs/action/FollowPath_Result":
        "RIHS01_432bc8fc1c0de59f8181d00bf8dcc7d58e76cebcfd2de471361e62f468ad4428",
    "nav2_msgs/action/FollowPath_Feedback":
        "RIHS01_496acbe672234cdb70be4f93d28a22aabbf441958e2e1ff443a44a96e9f3185b",
    "nav2_msgs/action/FollowPath_SendGoal":
        "RIHS01_5b662aee1159e1d7e7b5f8fef21f556b8bc67c818c730a68e18bb29b85f66946",
    "nav2_msgs/action/FollowPath_GetResult":
        "RIHS01_8ab4c588c878f0e997316ec559f172bb56fc210b484c2f6b280d391d3bd6890f",
    "nav2_msgs/action/FollowPath_FeedbackMessage":
        "RIHS01_3f4008700ba56ac4c82b01ef2b7fdd3fc18dc194399c48e5c43ebf8008b891d5",
    "nav2_msgs/msg/SpeedLimit":
        "RIHS01_83d8e4e842559f4d9a988b19d31b162216ec738536389f98438d1a166f91845a",
    "map_msgs/msg/OccupancyGridUpdate":
        "RIHS01_c4095b0be2e4363f8978a1570e0293ee093436f1e1c61d99b48502ac317025e8",
}
