# core/loop: the closed loop (added with the controller issue)
