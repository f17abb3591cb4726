"""The pipe insertion's topics in the recorder's defaults and the bag writer's definitions."""


def test_the_pipe_topics_are_recorded_and_their_definitions_found():
    """The recorder records the pipe insertion's topics by default, and the bag writer finds
    the definitions of their types (PipeTruth is softarm_msgs', WrenchStamped a standard one)."""
    from softarm_control.bag import MessageDefinitions
    from softarm_control.recorder import DEFAULT_TOPICS
    assert {'stage/force', 'sim/pipe_truth', 'stage/linear_state', 'stage/translate/_action/status'} <= set(DEFAULT_TOPICS)
    defs = MessageDefinitions()
    for t in ('softarm_msgs/msg/PipeTruth', 'geometry_msgs/msg/WrenchStamped', 'softarm_msgs/msg/LinearStageState',
              'softarm_msgs/action/TranslateStage_FeedbackMessage'):
        text, rihs = defs.get(t)
        assert text and rihs.startswith('RIHS01_'), t
    assert 'float64 tip_arc' in defs.get('softarm_msgs/msg/PipeTruth')[0]
