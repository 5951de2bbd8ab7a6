import os
from glob import glob

from setuptools import find_packages, setup

package_name = 'stage_planner'


def policy_files():
    """(share/stage_planner/policies/DIR, [NAME.pt, NAME.json]) per directory: the committed policies
    with their model cards. ``policies`` is a committed link to the checkout's policies/ directory."""
    out = {}
    for pt in sorted(glob('policies/**/*.pt', recursive=True)):
        card = pt[:-len('.pt')] + '.json'
        out.setdefault(os.path.join('share', package_name, os.path.dirname(pt)), []).extend(
            [pt] + ([card] if os.path.isfile(card) else []))
    return sorted(out.items())


setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
        ('share/' + package_name + '/launch', glob('launch/*.launch.py')),
        ('share/' + package_name + '/rviz', glob('rviz/*.rviz')),
        ('share/' + package_name + '/foxglove', glob('foxglove/*.json')),
    ] + policy_files(),
    install_requires=['setuptools', 'numpy', 'torch', 'threadpoolctl', 'PyYAML', 'topo_map', 'stage_msgs_py'],
    extras_require={'test': ['pytest']},
    zip_safe=True,
    maintainer='STAGE team',
    maintainer_email='stage@example.org',
    description='Per-robot STAGE planner node and the STAGE learning core.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'stage-train = stage_planner.cli.train:main',
            'stage-distill = stage_planner.cli.distill:main',
            'stage-eval = stage_planner.cli.eval:main',
            'stage-exact = stage_planner.cli.exact:main',
            'stage-planner = stage_planner.ros.planner_node:main',
            'stage-bringup = stage_planner.bringup.cli:main',
            'stage-lab-demo = stage_planner.demo.lab_demo:main',
            'stage-rollout = stage_planner.cli.rollout:main',
            'stage-lifecycle = stage_planner.ros.lifecycle_cli:main',
        ],
    },
)
